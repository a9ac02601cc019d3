"""`t2fpv-bench plugins` (not implemented yet)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Register the sub-command (placeholder until implemented)."""
