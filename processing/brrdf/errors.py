"""The one error type of the bispectral BRRDF numerics and files."""
from __future__ import annotations


class BrrdfError(ValueError):
    """Bad input or a failed BRRDF step; the message is one line naming the file or parameter."""
