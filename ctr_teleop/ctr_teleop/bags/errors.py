"""The one error type of the bag tools: what is wrong with which path, and what to do about it."""

from __future__ import annotations


class BagError(RuntimeError):
    """A bag cannot be written, read or recovered; the message names the path and the reason."""


class IncompleteBagError(BagError):
    """A bag whose writer never closed it (killed, crashed, disk full): `ctr-bag recover` can fix it."""
