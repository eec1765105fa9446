"""Real trajectory data: the canonical interaction format, readers (DUT, canonical
CSV), the paper's extraction pipeline, the start-state KDE and the split helpers."""

from data.canonical.load import (
    COLUMNS,
    DataFormatError,
    InteractionSet,
    Pair,
    load_set,
    make_set,
    meta_path,
    write_set,
)

__all__ = [
    "COLUMNS",
    "DataFormatError",
    "InteractionSet",
    "Pair",
    "load_set",
    "make_set",
    "meta_path",
    "write_set",
]
