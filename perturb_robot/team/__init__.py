"""The human-robot team: communication protocol, partners, co-learning, sessions, logs."""
