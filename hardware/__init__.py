"""The real table: Arduino lights and buttons over a framed serial link, offline speech,
hardware-in-loop runs."""
