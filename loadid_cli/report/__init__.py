"""loadid_cli.report package."""
