"""Status and reason codes that also read as words (results tables, messages, logs)."""

from __future__ import annotations

import enum


class LabelledIntEnum(enum.IntEnum):
    """An IntEnum whose members are labelled by their lower-case names: ``Halt.SUCCESS.label == "success"``."""

    @property
    def label(self) -> str:
        return self.name.lower()
