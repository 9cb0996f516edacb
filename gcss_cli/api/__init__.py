"""The pipeline of stages on a task: what `import gcss_cli` offers."""
