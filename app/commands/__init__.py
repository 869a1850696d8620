"""One module per `lesionmap` subcommand."""
