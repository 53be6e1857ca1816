"""The one way the scripts read their command line and turn user errors into a one-line message and an exit status.

A script's command line is one dataclass whose every field has a docstring (CleanRL's way): :func:`parse` reads it
with tyro, ``--help`` shows the docstrings, and a usage error is one line, ``error: <message> (see <prog> --help)``
on stderr with exit status 2, in argparse's words (``argument --num-envs: invalid int value: '1e9'``) instead of
tyro's box. Field names are the flags (``num_envs``: ``--num-envs``); ``tyro.conf.arg(name=...)`` renames one
(``duration_s``: ``--duration``); a bool is a single flag that flips its default (``--overwrite``, ``--no-figures``);
:func:`nargs` makes a field take several values. Unlike argparse, tyro takes no abbreviated flags (``--num-e``),
and a docstring's line breaks stay in ``--help``.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import typing
from collections.abc import Callable, Sequence
from typing import Any, NoReturn, TypeVar

T = TypeVar("T")


class UsageError(Exception):
    """A command line that does not parse: :func:`parse` prints it as one line and exits with status 2."""


def prog_name(prog: str | None = None) -> str:
    """``prog``, else the script's file name, as argparse names it in its messages."""
    return prog or os.path.basename(sys.argv[0])


def usage_error(message: str, prog: str | None = None) -> NoReturn:
    """``error: <message> (see <prog> --help)`` on stderr and ``SystemExit(2)``, as argparse's ``error``."""
    print(f"error: {message} (see {prog_name(prog)} --help)", file=sys.stderr)
    raise SystemExit(2)


def parse(
    cls: type[T],
    argv: Sequence[str] | None = None,
    *,
    prog: str | None = None,
    description: str | None = None,
    default: T | None = None,
    rest_into: str | None = None,
) -> T:
    """``argv`` (None: ``sys.argv[1:]``) as a ``cls``, by tyro; a usage error is one line and ``SystemExit(2)``.

    ``description`` heads ``--help`` (default: ``cls``'s docstring); ``default`` is an instance whose values are the
    defaults. ``rest_into`` names a positional list or tuple field that also takes the bare tokens found between or
    after the options (argparse's ``parse_intermixed_args``: ``train.py a=1 --seed 2 b=3``)."""
    import tyro
    from tyro import _errors  # tyro's parse-error hook (private: pyproject pins tyro's version)

    prog = prog_name(prog)

    def hook(event) -> None:
        raise UsageError(_message(event))

    extra = {} if default is None else {"default": default}
    try:
        with _errors.on_parse_error(hook):
            out = tyro.cli(
                cls,
                args=list(sys.argv[1:] if argv is None else argv),
                prog=prog,
                description=description,
                config=(tyro.conf.FlagCreatePairsOff,),
                return_unknown_args=rest_into is not None,
                **extra,
            )
    except UsageError as exc:
        usage_error(str(exc), prog)
    if rest_into is None:
        return out
    out, rest = out
    flags = [token for token in rest if token.startswith("-")]
    if flags:
        usage_error(f"unrecognized arguments: {' '.join(flags)}", prog)
    taken = getattr(out, rest_into)
    return dataclasses.replace(out, **{rest_into: type(taken)([*taken, *rest])})


def given(flag: str, argv: Sequence[str] | None = None) -> bool:
    """Whether the option ``flag`` (``--grid-speeds``) is on the command line ``argv`` (None: ``sys.argv[1:]``):
    ``--flag``, ``--flag=value``, or spelt with underscores, which tyro also reads."""
    names = {flag, "--" + flag[2:].replace("-", "_")}
    return any(token.split("=", 1)[0] in names for token in (sys.argv[1:] if argv is None else argv))


def nargs(
    kind: Callable[[str], Any] = str,
    count: int | str = "+",
    metavar: str | None = None,
    choices: Sequence[str] | None = None,
):
    """A field of several values, as argparse's ``nargs``: ``count`` values (an int), at least one (``"+"``) or any
    number (``"*"``), each converted by ``kind``; the field holds them as a tuple. Use it as
    ``Annotated[tuple[float, ...], nargs(float, metavar="V")]``; a value ``kind`` refuses is argparse's
    ``invalid <kind> value: 'x'`` (a ``kind`` may raise its own ``ValueError`` message instead)."""
    from tyro.constructors import PrimitiveConstructorSpec

    name = getattr(kind, "__name__", "value")
    one = metavar or ("{" + ",".join(choices) + "}" if choices else name.upper())

    def convert(token: str):
        try:
            return kind(token)
        except ValueError as exc:
            raise ValueError(str(exc) if kind not in (int, float) else f"invalid {name} value: {token!r}") from None

    def from_str(tokens: list[str]) -> tuple:
        if count == "+" and not tokens:
            raise ValueError("expected at least one argument")
        return tuple(convert(t) for t in tokens)

    if isinstance(count, int):
        shown = metavar or " ".join([one] * count)
    else:
        shown = f"{one} [{one} ...]" if count == "+" else f"[{one} ...]"
    return PrimitiveConstructorSpec(
        nargs="*" if isinstance(count, str) else count,
        metavar=shown,
        instance_from_str=from_str,
        is_instance=lambda value: value is None or isinstance(value, tuple | list),
        str_from_instance=lambda value: ["None"] if value is None else [str(v) for v in value],
        choices=None if choices is None else tuple(choices),
    )


def _message(event) -> str:
    """One line in argparse's words for one of tyro's parse-error events."""
    from tyro import _errors as e

    def flags(arguments) -> list[str]:
        return [a.arg.display_name() for a in arguments]

    if isinstance(event, e.UnrecognizedArgs):
        return f"unrecognized arguments: {' '.join(event.tokens)}"
    if isinstance(event, e.MissingArgs):
        return f"the following arguments are required: {', '.join(flags(event.missing_arguments))}"
    if isinstance(event, e.MissingMutexGroup):
        return f"one of the arguments {' '.join(flags(event.groups[0]))} is required"
    if isinstance(event, e.MutexConflict):
        return f"argument {event.second_token}: not allowed with argument {event.first_token}"
    if isinstance(event, e.InvalidChoice):
        allowed = ", ".join(
            repr(c) for c in _choices(event.argument.field.type_stripped) or event.choices if c != "None"
        )
        return f"argument {event.argument.display_name()}: invalid choice: {event.value!r} (choose from {allowed})"
    if isinstance(event, e.BadValue):
        n = event.argument.lowered.nargs
        want = f"expected {n} arguments" if isinstance(n, int) and n > 1 else "expected one argument"
        what = want if event.reason == "too_few_values" else f"ignored explicit argument {event.offending_value!r}"
        return f"argument {event.argument.display_name()}: {what}"
    if isinstance(event, e.InstantiationFailure):
        text = _value_message(event.message)
        return f"argument {event.argument.display_name()}: {text}" if event.argument is not None else text
    return type(event).__name__  # an event of a newer tyro: its name at least


def _choices(annotation) -> list[str]:
    """The values of the ``Literal`` in ``annotation`` (through ``X | None``), in their order (tyro's event holds
    them in a set's)."""
    if typing.get_origin(annotation) is typing.Literal:
        return [str(v) for v in typing.get_args(annotation)]
    return [c for arg in typing.get_args(annotation) for c in _choices(arg)]


def _value_message(message: str) -> str:
    """tyro's message for a value it could not convert, as argparse says it: of a ``T | None`` field the line of
    ``T``, and Python's ``int()`` / ``float()`` wording as ``invalid int value: 'x'``."""
    lines = [line.strip() for line in message.splitlines() if line.strip()]
    if lines and lines[0].startswith("no type matching"):
        alternatives = [line[2:] for line in lines if line.startswith("- ") and "NoneType" not in line.split(": ")[0]]
        lines = [alternatives[-1].split(": ", 1)[-1]] if alternatives else lines
    text = lines[0] if lines else message
    text = re.sub(r"^invalid literal for int\(\) with base 10: (.*)$", r"invalid int value: \1", text)
    text = re.sub(r"^could not convert string to float: (.*)$", r"invalid float value: \1", text)
    text = re.sub(r"input length \d+ did not match expected argument count (\d+).*", r"expected \1 arguments", text)
    return re.sub(r"\[/?bold\]", "", text)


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
