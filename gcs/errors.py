"""Errors shared across gcs."""


class UserError(Exception):
    """Bad input from the user (a file, a field, a value): the CLI prints it as one line."""
