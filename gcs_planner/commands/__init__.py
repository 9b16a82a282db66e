"""Command modules of the gcs-planner CLI (one module per subcommand)."""
