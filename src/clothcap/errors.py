"""The one exception type for user errors (bad input files, bad arguments)."""


class ClothcapError(Exception):
    """A user error: the message names the file or argument and what is wrong.

    The CLI prints it as one line and exits non-zero, without a traceback.
    """
