"""Errors that mean "the user's input is wrong" (as opposed to a bug): stages report them in one line."""


class InputError(ValueError):
    """Bad input data or parameters; the message names the file, episode, key or parameter and its value."""
