"""Subcommands of the `exoglove` command line."""
