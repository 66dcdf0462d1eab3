"""The one error type the command line reports (`architecture.md`, failure policy)."""


class HairfitError(Exception):
    """A problem with the user's input or files, reported by the CLI as one line.

    The message names the file (where there is one) and what is wrong with it.
    `exit_code` is the command's exit status for it (2, or what a command's contract says).
    """

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(message)
        self.exit_code = exit_code
