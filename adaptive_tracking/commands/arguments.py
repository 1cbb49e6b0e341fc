"""argparse value types shared by the subcommands: each refuses a bad value with a message
that names the flag and the value (argparse then prints it as one line and exits 2)."""

from __future__ import annotations

import argparse
import math


def _number(flag: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{flag} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{flag} {text!r} must be finite")
    return value


def positive(flag: str):
    """argparse type: a finite number > 0."""

    def parse(text: str) -> float:
        value = _number(flag, text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{flag} {text!r} must be > 0")
        return value

    return parse


def non_negative(flag: str):
    """argparse type: a finite number >= 0."""

    def parse(text: str) -> float:
        value = _number(flag, text)
        if value < 0:
            raise argparse.ArgumentTypeError(f"{flag} {text!r} must be >= 0")
        return value

    return parse


def fraction(flag: str):
    """argparse type: a number in [0, 1)."""

    def parse(text: str) -> float:
        value = _number(flag, text)
        if not 0 <= value < 1:
            raise argparse.ArgumentTypeError(f"{flag} {text!r} must be in [0, 1)")
        return value

    return parse


def vector(flag: str, size: int | None = 3):
    """argparse type: comma-separated finite numbers ('0,0,0.1'), `size` of them if given."""

    def parse(text: str) -> tuple[float, ...]:
        parts = [p for p in text.replace(" ", "").split(",") if p != ""]
        values = tuple(_number(flag, p) for p in parts)
        if not values or (size is not None and len(values) != size):
            want = f"{size} numbers" if size else "numbers"
            raise argparse.ArgumentTypeError(f"{flag} {text!r}: expected {want} separated by commas")
        return values

    return parse


def integer_at_least(flag: str, minimum: int):
    """argparse type: an integer >= `minimum`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} {text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{flag} {text!r} must be >= {minimum}")
        return value

    return parse


seed = integer_at_least("--seed", 0)


def gain_overrides(flag: str):
    """argparse type: gain overrides 'name=value,name=value'; a diagonal gain is written with
    ':' between its entries ('eta=100:100:50'). Names and values are checked by the gains
    dataclass later (it knows which names exist and what must be positive)."""

    def parse(text: str) -> dict[str, float | tuple[float, ...]]:
        overrides: dict[str, float | tuple[float, ...]] = {}
        for item in (part.strip() for part in text.split(",")):
            name, sign, value = item.partition("=")
            if not sign or not name.strip() or not value.strip():
                raise argparse.ArgumentTypeError(
                    f"{flag} {text!r}: expected name=value pairs separated by commas, "
                    "e.g. k=100,k_p=50"
                )
            entries = tuple(_number(f"{flag} {name.strip()}", v) for v in value.split(":"))
            overrides[name.strip()] = entries[0] if len(entries) == 1 else entries
        return overrides

    return parse
