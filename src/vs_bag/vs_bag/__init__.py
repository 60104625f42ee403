"""MCAP bags of episodes: a streaming reader, CDR decoding, and the vs-bag tools (info, metrics, plot, export, replay)."""
