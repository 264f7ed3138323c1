"""Output files written all or nothing: staged beside the output directory, then moved in.

One mechanism for every writer (CLI subcommands, bags, the analysis node): files are written
into a temporary directory next to ``out`` (the same file system), and only when every one
is complete are they renamed into ``out`` (os.replace, atomic per file). A failure before
that — bad input found late, a full disk, an unwritable place — removes the staging
directory and leaves ``out`` as it was (not even created); an existing directory where a
file must go is refused before anything is moved.

An output directory holds one run's answer, never a mix: each commit writes a manifest
(``.gyro_allan_outputs.json``, the files it wrote) and removes the files an earlier run's
manifest lists that this run did not write (a run on fewer axes, without a plot, a fleet
of fewer bags), saying so in one ``note:`` line. Files the package did not write are never
touched. ``replace=False`` (simulate's one named file in a shared directory) keeps them.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from gyro_allan.errors import InputError

#: the files one commit wrote into its directory, relative paths (JSON list)
MANIFEST = ".gyro_allan_outputs.json"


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

    def __init__(self, out: Path, replace: bool = True) -> None:
        self.out = check_writable(out)
        self.stage: Path | None = None
        self.replace = replace
        self.adopted: list[Path] = []
        #: the earlier run's files this commit removed (relative paths)
        self.removed: list[str] = []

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

    def adopt(self, relative: str | Path) -> None:
        """A subdirectory another Outputs committed for this run (a fleet's bag): its files
        (its manifest) count as this run's, so they are kept now and removed by a later run
        that does not write them."""
        self.adopted.append(Path(relative))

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
        if self.replace:
            written = {f.relative_to(self.stage).as_posix() for f in files}
            for sub in self.adopted:
                written |= {(sub / r).as_posix() for r in read_manifest(self.out / sub)} | {(sub / MANIFEST).as_posix()}
            self._remove_stale(read_manifest(self.out) - written)
            tmp = self.out / f"{MANIFEST}.tmp"
            try:     # the outputs are in place: a manifest that cannot be written is only a note
                tmp.write_text(json.dumps(sorted(written), indent=0) + "\n")
                os.replace(tmp, self.out / MANIFEST)
            except OSError as err:
                tmp.unlink(missing_ok=True)
                print(f"note: could not write {self.out / MANIFEST} ({err.strerror or err}): a later run into "
                      f"{self.out} cannot tell this run's files from others", file=sys.stderr)

    def _remove_stale(self, stale: set[str]) -> None:
        """Remove an earlier run's files (manifest entries) this run did not write, then the
        directories they leave empty; one note line says what went."""
        kept = []
        root = self.out.resolve()
        for rel in sorted(stale):
            p = self.out / rel
            try:
                # through a directory since replaced by a link elsewhere: not this run's to remove
                inside = p.parent.resolve().is_relative_to(root)
                if inside and (p.is_file() or p.is_symlink()):
                    p.unlink()
                    self.removed.append(rel)
                    for d in p.parents:
                        if d == self.out or not d.is_relative_to(self.out) or any(d.iterdir()):
                            break
                        d.rmdir()
            except OSError:
                kept.append(rel)
        if self.removed or kept:
            shown = ", ".join(self.removed[:4]) + (", …" if len(self.removed) > 4 else "")
            print(f"note: removed {len(self.removed)} file(s) an earlier run wrote in {self.out} that this run "
                  f"does not write ({shown})" + (f"; could not remove {', '.join(kept)}" if kept else ""),
                  file=sys.stderr)


def read_manifest(directory: Path) -> set[str]:
    """The relative paths an earlier commit into directory wrote (empty without a readable
    manifest; entries leaving the directory are ignored)."""
    try:
        entries = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError):
        return set()
    if not isinstance(entries, list):
        return set()
    return {e for e in entries if isinstance(e, str) and e and not Path(e).is_absolute()
            and ".." not in Path(e).parts}
