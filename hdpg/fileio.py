"""Every file hdpg writes goes through :func:`atomic_write`.

The data go to a temporary file in the target's folder (a random name starting
with ``.tmp-``), are flushed and fsynced, get the mode a plain ``open()`` would
give (0666 less the umask, not mkstemp's 0600), and are then renamed over the
target; the folder is fsynced so that the rename itself survives a crash. A
reader, a crash or a SIGKILL at any moment sees no file, the old file or the
whole new one, and a failed write leaves no temporary file behind.

With ``overwrite=False`` the last step is a hard link instead of a rename, which
fails rather than replace a file that appeared meanwhile (FileExistsError).
"""
import contextlib
import json
import os
import tempfile

TMP_PREFIX = ".tmp-"


def _umask_mode():
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _fsync_dir(directory):
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems do not sync folders
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path, mode="wb", overwrite=True, newline=None):
    """Open a temporary file for writing (``mode`` "wb" or "w"); on a clean exit of
    the ``with`` block it replaces ``path`` as the module docstring says.

    Raises FileExistsError when ``path`` exists and not ``overwrite``, and
    FileNotFoundError / PermissionError / NotADirectoryError (from the OS) when
    the folder cannot take the file, naming ``path``, not the temporary file.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', not {mode!r}")
    path = os.fspath(path)
    if not overwrite and os.path.lexists(path):
        raise FileExistsError(f"{path} exists")
    directory = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + os.path.basename(path) + "-",
                                   dir=directory)
    except OSError as e:
        raise type(e)(e.errno, f"cannot write {path}: {e.strerror}") from None
    try:
        with os.fdopen(fd, mode, newline=newline) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _umask_mode())
        if overwrite:
            os.replace(tmp, path)
        else:
            _link_new(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
    _fsync_dir(directory)


def _link_new(tmp, path):
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise FileExistsError(f"{path} exists") from None
    except OSError:  # no hard links on this file system: check, then rename
        if os.path.lexists(path):
            raise FileExistsError(f"{path} exists") from None
        os.replace(tmp, path)


def write_bytes(path, data, overwrite=True):
    """Write ``data`` (bytes) to ``path`` atomically."""
    with atomic_write(path, "wb", overwrite=overwrite) as f:
        f.write(data)


def write_text(path, text, overwrite=True):
    """Write ``text`` (str) to ``path`` atomically."""
    with atomic_write(path, "w", overwrite=overwrite, newline="") as f:
        f.write(text)


def write_json(path, obj):
    """Write ``obj`` as indented, key-sorted JSON to ``path`` atomically."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def remove_stale_temporaries(directory, name):
    """Delete the temporary files that a killed write of ``name`` left in ``directory``."""
    prefix = TMP_PREFIX + name + "-"
    for entry in os.listdir(directory):
        if entry.startswith(prefix):
            os.unlink(os.path.join(directory, entry))
