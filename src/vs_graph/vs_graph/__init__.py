"""The node graph's contract in code: topics, QoS, message conversions, parameters, node runtime."""
