"""Output files written all or nothing: staged beside the output directory, then moved in.

One mechanism for every writer (CLI subcommands, bags, the analysis node): files are written
into a temporary directory next to ``out`` (the same file system), and only when every one
is complete are they renamed into ``out`` (os.replace, atomic per file). A failure before
that — bad input found late, a full disk, an unwritable place — removes the staging
directory and leaves ``out`` as it was (not even created); an existing directory where a
file must go is refused before anything is moved.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from gyro_allan.errors import InputError


def _existing_ancestor(path: Path) -> Path:
    while not path.exists():
        path = path.parent
    return path


def check_writable(out: Path) -> Path:
    """Refuse an ``out`` that cannot become a directory, without creating anything."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"output {out} exists and is not a directory — choose another --out")
    base = _existing_ancestor(out)
    if not base.is_dir():
        raise InputError(f"output {out}: {base} is a file — choose another --out")
    if not os.access(base, os.W_OK | os.X_OK):
        raise InputError(f"cannot write into {base} (permission denied) — choose a writable --out")
    return out


class Outputs:
    """``with Outputs(out) as o: write(o.path("model.json"))``: all files appear at exit, or none."""

    def __init__(self, out: Path) -> None:
        self.out = check_writable(out)
        self.stage: Path | None = None

    def __enter__(self) -> Outputs:
        base = _existing_ancestor(self.out)
        try:
            self.stage = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.partial-", dir=base))
        except OSError as exc:
            raise InputError(f"cannot write into {base} ({exc.strerror}) — choose a writable --out") from None
        return self

    def path(self, relative: str | Path) -> Path:
        """Where to write the file that will be ``out / relative``."""
        p = self.stage / relative
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def final(self, relative: str | Path) -> Path:
        return self.out / relative

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if isinstance(exc, OSError):
                raise exc
            if exc_type is None:
                self._commit()
        except OSError as err:      # while writing (exc) or moving in (_commit)
            raise InputError(f"cannot write {self.out} ({err.strerror or err}) — free disk space or choose "
                             f"another --out; nothing was written") from None
        finally:
            if self.stage is not None and self.stage.exists():
                shutil.rmtree(self.stage, ignore_errors=True)
        return False

    def _commit(self) -> None:
        files = sorted(p for p in self.stage.rglob("*") if p.is_file())
        for f in files:
            dest = self.out / f.relative_to(self.stage)
            if dest.is_dir():
                raise InputError(f"{dest} is a directory where an output file goes — remove it or choose "
                                 f"another --out; nothing was written")
        for f in files:
            dest = self.out / f.relative_to(self.stage)
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(f, dest)
