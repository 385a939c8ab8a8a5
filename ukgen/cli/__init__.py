"""The command line: argument parsing only; every verb calls the library API."""
