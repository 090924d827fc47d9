"""Lists of values from the command line: "start:stop:step" ranges and comma-separated values."""

from __future__ import annotations

import math

DECIMALS = 6
"""Values are rounded to 1e-6 of their unit, so that 0.5 + 3 × 0.05 is 0.65."""


def parse_values(text: str, option: str, unit: str = "",
                 allowed: tuple[float, float] | None = None, max_values: int | None = None,
                 example: str = "0:0.3:0.05") -> tuple[float, ...]:
    """Values, in the order given, from "start:stop:step" (stop included when the steps reach
    it), a comma-separated list, or both ("0.5:1.0:0.25,1.6"), rounded to `DECIMALS`.

    Args:
        text: what the user typed.
        option: the option's name, for the error messages (e.g. "--speeds").
        unit: the values' unit, for the messages (e.g. "m/s").
        allowed: (low, high) every value must lie in, or None.
        max_values: the most values allowed, or None.
        example: a valid `text`, shown in the message for a malformed one.

    Raises:
        ValueError: naming `option` and the bad item: not numbers, not finite, outside
            `allowed`, step <= 0, start above stop, a repeated value, or too many values.
    """
    suffix = f" {unit}" if unit else ""
    values: list[float] = []
    for item in text.split(","):
        try:
            numbers = [float(part) for part in item.strip().split(":")]
        except ValueError:
            numbers = []
        if len(numbers) not in (1, 3) or not all(map(math.isfinite, numbers)):
            raise ValueError(f"{option} item {item!r} must be a number or start:stop:step"
                             f"{' in ' + unit if unit else ''} (e.g. {example})")
        for value in numbers[:2]:
            if allowed is not None and not allowed[0] <= value <= allowed[1]:
                raise ValueError(f"{option} item {item!r}: {value:g}{suffix} is outside the "
                                 f"allowed range [{allowed[0]}, {allowed[1]}]{suffix}")
        if len(numbers) == 1:
            values.append(round(numbers[0], DECIMALS))
            continue
        start, stop, step = numbers
        if step <= 0:
            raise ValueError(f"{option} item {item!r}: step {step:g}{suffix} must be > 0")
        if start > stop:
            raise ValueError(f"{option} item {item!r}: start {start:g}{suffix} is above stop "
                             f"{stop:g}{suffix}")
        n = math.floor((stop - start) / step + 1e-9) + 1
        if max_values is not None and n + len(values) > max_values:
            raise ValueError(f"{option} {text!r} gives more than {max_values} values; use a "
                             f"coarser step")
        values.extend(round(start + i * step, DECIMALS) for i in range(n))
    repeated = sorted({v for v in values if values.count(v) > 1})
    if repeated:
        raise ValueError(f"{option} {text!r} repeats "
                         f"{', '.join(f'{v:g}' for v in repeated)}{suffix}")
    return tuple(values)
