"""Writing the files a command was asked for: errors that name the option and the file."""

from __future__ import annotations

from contextlib import contextmanager


@contextmanager
def writing(option: str, path):
    """An OSError while writing an output (a full disk, a vanished folder) names the option and
    the file, not only the system's reason ("No space left on device")."""
    try:
        yield
    except OSError as e:
        raise OSError(f"{option} {path}: {e.strerror or e}") from None
