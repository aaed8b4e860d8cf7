"""One module per `grc-hil` subcommand (see grc_hil/cli.py)."""
