"""The `taskctl` command line: argument parsing, one-shot clients, run, demo, figure."""
