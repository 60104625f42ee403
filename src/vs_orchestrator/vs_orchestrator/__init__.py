"""Orchestrator CLI running sweeps of episodes over the workbench nodes."""
