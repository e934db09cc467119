"""SI base-unit exponents of unit symbols (FMI 2.0 ``<BaseUnit>``, SSP ``ssc:BaseUnit``).

A unit is written as the FMUs of this project write it: factors joined by ``.``, divided by
``/`` (every factor after a ``/`` is in the denominator), each factor a symbol with an optional
integer exponent: ``m/s2``, ``N.m``, ``kg.m2/rad2``, ``m/s2/s``, ``1/s``, ``1``.

* :func:`base_unit(unit)` -> ``{"kg": 1, "m": 1, "s": -2}`` (zero exponents left out), or None
  when a symbol is unknown;
* :data:`BASE_SYMBOLS` -- the attribute names of FMI 2.0's ``<BaseUnit>`` exponents.

Plain Python, no FMI imports (the slave base writes the UnitDefinitions of every block with it,
the orchestrator compares connected units and exports SSP units with it).
"""
from __future__ import annotations

import re

#: the exponent attributes of an FMI 2.0 <BaseUnit> (and of SSP's ssc:BaseUnit), in schema order
BASE_SYMBOLS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

#: symbol -> its SI base-unit exponents
SYMBOLS = {"m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "rad": {"rad": 1}, "A": {"A": 1},
           "K": {"K": 1}, "mol": {"mol": 1}, "cd": {"cd": 1}, "N": {"kg": 1, "m": 1, "s": -2},
           "W": {"kg": 1, "m": 2, "s": -3}, "J": {"kg": 1, "m": 2, "s": -2}, "Hz": {"s": -1},
           "Pa": {"kg": 1, "m": -1, "s": -2}, "1": {}}
_FACTOR = re.compile(r"^([A-Za-z]+|1)(-?\d+)?$")


def base_unit(unit: str) -> dict | None:
    """'kg.m2/rad2' -> {'kg': 1, 'm': 2, 'rad': -2}; '1' -> {}; None if a symbol is unknown."""
    if not unit:
        return None
    out: dict = {}
    for i, part in enumerate(unit.split("/")):
        sign = 1 if i == 0 else -1
        for factor in part.split("."):
            m = _FACTOR.match(factor.strip())
            if not m or m.group(1) not in SYMBOLS:
                return None
            e = int(m.group(2) or 1)
            for sym, k in SYMBOLS[m.group(1)].items():
                out[sym] = out.get(sym, 0) + sign * e * k
    return {k: v for k, v in out.items() if v}
