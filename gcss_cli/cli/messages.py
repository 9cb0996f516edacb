"""Words a command ends with whatever stage it is in, in a module that imports nothing (the
entry point prints them while the rest is still being imported).
"""

INTERRUPTED = "interrupted"  # a Ctrl-C, wherever it lands
KEPT = "earlier outputs were left as they were"
