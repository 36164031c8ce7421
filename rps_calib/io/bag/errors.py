"""Errors raised by the bag library."""


class BagError(Exception):
    """A bag directory, MCAP file or ``metadata.yaml`` that cannot be used as asked.

    The message names the file, the field and what was expected, and says how
    to repair the bag where that is possible (``rps-calib bag recover DIR``).
    """


class DefinitionNotFoundError(BagError, LookupError):
    """A message type whose ``.msg`` or ``.json`` file is in no installed package."""
