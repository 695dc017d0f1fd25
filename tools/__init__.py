"""The ``hil`` command: one module per subcommand, each thin over hil's API."""
