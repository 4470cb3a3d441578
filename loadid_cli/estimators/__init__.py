"""loadid_cli.estimators package."""
