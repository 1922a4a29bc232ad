"""What every command line of the project shares: refusals in one line."""

from __future__ import annotations

import argparse
import errno
import sys


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose refusals are one line (``prog: message (see prog --help)``),
    not the usage block: a bad flag reads like every other bad input. (argparse makes
    sub-command parsers of their parent's class: they refuse the same way.)"""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


_ADVICE = {
    errno.EACCES: "a read-only folder or file, or not yours: use another path or change its "
    "permissions",
    errno.ENOSPC: "the disk is full: free some space or use another disk",
    errno.ENOTDIR: "a part of the path is a file, not a folder: use another path",
    errno.EISDIR: "a folder is in the way: name a file",
    errno.ENOENT: "check the path",
    errno.ELOOP: "the path is a loop of symbolic links: use the file itself",
}
_ADVICE[errno.EPERM] = _ADVICE[errno.EROFS] = _ADVICE[errno.EACCES]


def os_error_line(e: OSError) -> str:
    """An OSError of the file system (a read-only folder, a file where a folder should be, a
    full disk) as one line naming the path and what to do; a :class:`pipeline.io.WriteError`
    (an output that cannot be written) already is one."""
    from pipeline.io import WriteError

    if isinstance(e, WriteError):
        return str(e)
    why = e.strerror or str(e) or type(e).__name__
    where = "" if e.filename is None else f"{e.filename}: "
    if getattr(e, "filename2", None) is not None:
        where = f"{e.filename} -> {e.filename2}: "
    advice = _ADVICE.get(e.errno)
    return f"{where}{why}" + (f" ({advice})" if advice else "")


def exit_code(prog: str, main) -> int:
    """``main()``'s exit code, a file-system error (an unwritable --out, a file where a
    folder should be) said in one line as ``prog: ...`` with exit code 1: for the
    ``python -m`` entry points that are no stage (stages have :mod:`stages._cli`)."""
    try:
        return main()
    except OSError as e:
        print(f"{prog}: {os_error_line(e)}", file=sys.stderr)
        return 1
