"""loadid_cli.simulate package."""
