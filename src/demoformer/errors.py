"""The one exception that the command line turns into a one-line message and exit status 2."""


class UserError(Exception):
    """A mistaken input (unknown task, bad number, missing or corrupt file): the user can fix it."""
