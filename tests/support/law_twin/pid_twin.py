"""A test law's float half: the SIMC PID under its own name (tests/test_new_law.py copies this file to
``controllers/pid_twin.py`` of a copy of the tree, beside its C unit and its registry entry)."""

from __future__ import annotations

from .pid import PidController


class PidTwin(PidController):
    """The design's PID gains as a law of its own, ``PID-TWIN``.

    Parameters
    ----------
    design : controllers.design.Design
        The design whose ``pid`` gains it runs.
    """

    def __init__(self, design):
        super().__init__(design.pid, name="PID-TWIN")
