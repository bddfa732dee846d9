"""One line naming an exception and where in the learner's code it happened.

Used in the sandboxed worker (staged beside it) and in the self-checks, so an error reads the
same in the feedback and in the notebook. Standard library only.
"""
from __future__ import annotations

import traceback


def short_error(exc: BaseException, filename_hint: str | None = "<cell") -> str:
    """``TypeError: ... (cell phong, line 7: t = b / a)``: the last frame in the learner's code
    (frames whose file name starts with ``filename_hint``; any frame with ``None``), no traceback."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if filename_hint is None or (f.filename or "").startswith(filename_hint)]
    where = ""
    if frames:
        f = frames[-1]
        label = f.filename.strip("<>") + ", " if f.filename.startswith("<cell") else ""
        where = f" ({label}line {f.lineno}" + (f": {f.line.strip()}" if f.line else "") + ")"
    text = str(exc).strip().splitlines()[0][:300] if str(exc).strip() else ""
    return f"{type(exc).__name__}{': ' + text if text else ''}{where}"
