"""The one way the scripts turn user errors into a one-line message and an exit status."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser whose usage errors are one line too: ``error: <message> (see <prog> --help)``, exit 2."""

    def error(self, message: str):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


def first_line(exc: BaseException, limit: int = 200) -> str:
    """``Type: first line of the message`` (at most ``limit`` characters of it), for one-line user errors."""
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0][:limit]}" if text else type(exc).__name__


def best_line(exc: BaseException, prefer: tuple[str, ...] = (), limit: int = 300) -> str:
    """The line of ``exc``'s message that says the most (one with a ``prefer`` word, else the first), without the
    type, at most ``limit`` characters."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    best = next((line for line in lines if any(word in line for word in prefer)), lines[0])
    return best[:limit]


def run_cli(body: Callable[[], object], user_errors: tuple[type[BaseException], ...]) -> int:
    """Run ``body``; a ``user_errors`` exception prints ``error: <message>`` and returns 2, Ctrl-C returns 130."""
    try:
        body()
    except user_errors as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0
