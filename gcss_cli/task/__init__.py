"""The task file: its schema and the path it describes."""
