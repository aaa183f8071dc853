"""The compiled fire-table firmware under simavr (see board.py)."""
