"""The one error type the command line reports (`architecture.md`, failure policy)."""


class HairfitError(Exception):
    """A problem with the user's input or files, reported by the CLI as one line.

    The message names the file (where there is one) and what is wrong with it.
    """
