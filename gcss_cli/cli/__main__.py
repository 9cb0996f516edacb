"""`python -m gcss_cli.cli`: the command line."""

from gcss_cli.cli.entry import main

main()
