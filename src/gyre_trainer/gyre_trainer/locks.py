"""One writer per folder: a run folder, a bag, a results folder is written by one process at
a time. The lock is an fcntl.flock on a small file beside the folder (`.NAME.lock`), taken
before anything is written and held until the writer closes it or dies (the kernel drops it
then, so no lock outlives its process and none needs clearing by hand)."""
from __future__ import annotations

import fcntl
import os
import pathlib


class FolderLocked(ValueError):
    """Another live process writes this folder (named with its pid): refused, nothing
    changed."""


class FolderLock:
    def __init__(self, folder: str | os.PathLike, what: str) -> None:
        self.folder = pathlib.Path(folder)
        self.what = what
        self.path = self.folder.parent / f'.{self.folder.name}.lock'
        self._fd: int | None = None

    def acquire(self) -> 'FolderLock':
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors='replace').strip() or 'another process'
            os.close(fd)
            raise FolderLocked(f'{self.folder} is being written by {holder}: one {self.what} '
                               'per folder at a time (nothing was changed)') from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f'process {os.getpid()} ({self.what})'.encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> 'FolderLock':
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
