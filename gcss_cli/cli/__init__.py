"""The command line: translates arguments to API calls and results to text and exit codes."""
