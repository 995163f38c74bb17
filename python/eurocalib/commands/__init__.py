"""One module per CLI command (see eurocalib/cli.py)."""
