"""One module per `groundstation` subcommand (discovered by `groundstation.app.cli`)."""
