"""``key=value`` command-line arguments, Hydra style, of the programs that take a policy source
(``ebcadrl.evaluate``, ``ebcadrl.render``): their own options apart from the config overrides, and
the options' values checked."""

from __future__ import annotations

from collections.abc import Mapping, Sequence


def split_arguments(
    argv: Sequence[str], options: Mapping[str, str | None]
) -> tuple[dict[str, str | None], list[str]]:
    """Split ``key=value`` arguments into this command's ``options`` (defaults filled in) and the
    remaining config overrides (Hydra syntax, including ``+key=…`` and ``~key``)."""
    values = dict(options)
    overrides = []
    for arg in argv:
        if arg.startswith("~"):
            overrides.append(arg)
            continue
        key, sep, value = arg.partition("=")
        if not sep or not key:
            raise ValueError(f"argument {arg!r}: expected key=value (e.g. split=test)")
        if key in options:
            values[key] = value
        else:
            overrides.append(arg)
    return values, overrides


def parse_bool(key: str, value: str | None) -> bool:
    """``true``/``false`` (also 1/0, yes/no) of argument ``key``."""
    text = str(value).strip().lower()
    if text in ("true", "1", "yes", "on"):
        return True
    if text in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"{key}={value!r}: expected true or false")


def parse_int(key: str, value: str | None, *, minimum: int = 1, below: int | None = None,
              why: str = "") -> int:
    """An integer argument ``key`` >= ``minimum`` and, if given, < ``below`` (``why``: the reason)."""
    try:
        number = int(str(value))
    except ValueError:
        raise ValueError(f"{key}={value!r}: expected an integer") from None
    if number < minimum:
        raise ValueError(f"{key}={number}: must be >= {minimum}")
    if below is not None and number >= below:
        raise ValueError(f"{key}={number}: must be below {below}{f' ({why})' if why else ''}")
    return number


def parse_float(key: str, value: str | None, *, minimum: float = 0.0) -> float:
    """A float argument ``key`` >= ``minimum``."""
    try:
        number = float(str(value))
    except ValueError:
        raise ValueError(f"{key}={value!r}: expected a number") from None
    if not number >= minimum:
        raise ValueError(f"{key}={number}: must be >= {minimum}")
    return number
