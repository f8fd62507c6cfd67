"""Output folders that never look complete unless they are."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["staging"]


@contextmanager
def staging(out: Path) -> Iterator[Path]:
    """A temporary folder inside ``out`` whose files are moved into ``out`` on success.

    If the block raises (an error, Ctrl-C), the temporary folder is removed and ``out``
    keeps what it had: no half-written file ever carries a final name.
    """
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".cmffc-", dir=out))
    try:
        yield tmp
        for path in sorted(tmp.iterdir()):
            os.replace(path, out / path.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
