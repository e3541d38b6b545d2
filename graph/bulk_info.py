"""Information of the bulk linear system on the reported parameters (Schur complement): the
name graph.window_bulk imports, kept until the window imports graph.information."""
from __future__ import annotations

from northfinder.graph.information import schur_information as bulk_schur_information

__all__ = ["bulk_schur_information"]
