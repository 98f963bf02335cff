"""The one error path of the `boxfish` command line: every failure is one line, never a traceback.

`boxfish <command>: error: <what and what to do>`, exit 2 for a bad command line (`UsageError`, argparse),
1 for a failure at run time (`CliError` and anything else). `--debug` (or BOXFISH_DEBUG=1) shows the
traceback instead. Errors of the libraries underneath (zenoh, sockets, files) are translated into the
operator's terms here, in one place.
"""

from __future__ import annotations

import errno
import re

EXIT_RUNTIME = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class CliError(Exception):
    """A command failed at run time; the message says what happened and what to do (exit 1)."""

    exit_code = EXIT_RUNTIME


class UsageError(CliError):
    """The command line itself is wrong: an option value out of range, a missing file (exit 2)."""

    exit_code = EXIT_USAGE


_ADDR_IN_USE = re.compile(r"(?:tcp|udp)/([\w.\-\[\]:]+?):(\d+)")


def _zenoh_message(text: str) -> str | None:
    """Operator wording for the zenoh errors people meet (a taken port, an address not of this host)."""
    low = text.lower()
    if "address already in use" in low or "addrinuse" in low:
        m = _ADDR_IN_USE.search(text)
        where = f"{m.group(1)}:{m.group(2)}" if m else "the zenoh listen address"
        return (f"{where} is already in use (another boxfish process?): pick another port with "
                "--listen tcp/127.0.0.1:PORT, or --connect to the process that has it")
    if "cannot assign requested address" in low or "addrnotavail" in low:
        return "the --listen address is not an address of this host: use 127.0.0.1 or one of this host's addresses"
    if "invalid" in low and ("endpoint" in low or "locator" in low):
        return f"invalid zenoh endpoint: {text.splitlines()[0]} (expected tcp/HOST:PORT)"
    return None


def describe(exc: BaseException) -> str:
    """One line for the operator: what went wrong (and, where known, what to do)."""
    if isinstance(exc, CliError):
        text = str(exc)
    elif isinstance(exc, FileNotFoundError):
        text = f"no such file or directory: {exc.filename}" if exc.filename else str(exc)
    elif isinstance(exc, IsADirectoryError):
        text = f"{exc.filename} is a directory, not a file"
    elif isinstance(exc, PermissionError):
        text = f"permission denied: {exc.filename}" if exc.filename else str(exc)
    elif isinstance(exc, OSError) and exc.errno == errno.EADDRINUSE:
        text = f"address already in use ({exc.strerror}): choose another port"
    elif isinstance(exc, OSError) and exc.errno == errno.EADDRNOTAVAIL:
        text = "cannot bind that address: it is not an address of this host (use 127.0.0.1 or one of this host's)"
    elif isinstance(exc, KeyError):
        text = str(exc.args[0]) if exc.args else "unknown key"
    else:
        text = str(exc)
        zenoh_text = _zenoh_message(text) if type(exc).__module__.startswith("zenoh") or "zenoh" in text.lower() \
            else None
        if zenoh_text is not None:
            text = zenoh_text
        elif not isinstance(exc, ValueError | RuntimeError | OSError | TimeoutError):
            text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    text = text or type(exc).__name__
    first, *rest = [line.strip() for line in text.strip().splitlines() if line.strip()] or [text]
    return first if not rest else f"{first} ({'; '.join(rest[:2])})"
