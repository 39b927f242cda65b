"""The results folder of a run: its lock, and the temporary files a killed run leaves behind.

Every write into the folder is atomic (:func:`uhi_sim.output.write_atomic`: a temporary file renamed
over the result), and only one run writes into a folder at a time (:func:`run_lock`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
from collections.abc import Iterator
from pathlib import Path

from uhi_sim.errors import OutputError

LOCK_NAME = ".uhi-sim.lock"


@contextlib.contextmanager
def run_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on a results folder (released even when the process is killed).

    The first thing a run creates: the folder and ``folder/.uhi-sim.lock`` (an ``fcntl.flock`` lock
    the kernel drops with the process). A second run on a locked folder gets an
    :class:`~uhi_sim.errors.OutputError` and changes nothing there.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fh = open(folder / LOCK_NAME, "a+")
    except OSError as exc:
        raise OutputError(f"{folder}: cannot create the results folder or its lock file ({exc})") from None
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            pid = fh.read().strip()
            who = f" (pid {pid})" if pid.isdigit() else ""
            raise OutputError(f"{folder}: another uhi-sim run{who} is writing to this folder (lock {LOCK_NAME}); "
                              "wait for it to finish or choose another output.dir") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        yield
    finally:
        fh.close()


#: temporary files of :func:`~uhi_sim.output.write_atomic` / ``write_text_atomic``: ``.<name>.<random>.tmp``
_TEMPORARY = re.compile(r"^\.(?:.+\.nc|ranking\.csv)\.[^.]+\.tmp$")


def remove_temporaries(folder: Path) -> list[str]:
    """Delete the temporary files of writes a killed run left behind; returns their names.

    Only call with the folder's lock held: a running writer's temporary file looks the same.
    """
    gone = []
    for tmp in sorted(folder.iterdir()) if folder.is_dir() else []:
        if _TEMPORARY.match(tmp.name) and tmp.is_file():
            with contextlib.suppress(OSError):
                tmp.unlink()
                gone.append(tmp.name)
    return gone


def remove_run_products(folder: Path) -> None:
    """Delete the ranking and maps of the folder (``ranking.csv``, ``ranking_<area>.csv``, ``maps.png``,
    ``ranking.png``): they describe a complete run, and a run that computes anything makes them anew."""
    for path in [folder / "ranking.csv", folder / "maps.png", folder / "ranking.png", *folder.glob("ranking_*.csv")]:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
