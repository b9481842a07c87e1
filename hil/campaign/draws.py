"""The values of a campaign's spread and their draws: the distributions a campaign file may give a
key (:func:`parse_dist`, :class:`Dist`), the run ids, and the derived per-variant seeds and draws
(:func:`run_seed`, :func:`variant_values`). The draw of a value depends only on the master seed, the
variant index and the key's name, so adding a key or resuming leaves the other draws as they were.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hil.campaign.spec import CampaignSpec

DISTRIBUTIONS = {
    "fixed": {"value"},
    "uniform": {"low", "high"},
    "normal": {"mean", "std", "low", "high"},
    "lognormal": {"median", "sigma"},
    "choice": {"values", "weights"},
    "grid": {"values"},
}
REQUIRED = {"fixed": {"value"}, "uniform": {"low", "high"}, "normal": {"mean", "std"},
            "lognormal": {"median", "sigma"}, "choice": {"values"}, "grid": {"values"}}


class CampaignError(ValueError):
    """A campaign file, or a request on a campaign, that is malformed (the message names the key)."""


@dataclass(frozen=True)
class Dist:
    """One value of the spread: a distribution (or a grid, or a fixed value) over one key."""

    key: str
    kind: str
    args: dict[str, Any]

    @property
    def value_type(self) -> str:
        """What it draws: ``float`` (a continuous distribution), else the one type of its values
        (``bool``, ``int``, ``float``, ``str``; :func:`parse_dist` refused a mix)."""
        if self.kind in ("uniform", "normal", "lognormal"):
            return "float"
        return value_type(self.bounds()) or "str"

    @property
    def varied(self) -> bool:
        if self.kind in ("choice", "grid"):
            return len(self.args["values"]) > 1
        return self.kind != "fixed"

    def bounds(self) -> list[Any]:
        """The values that bound what this can draw (checked against the key's range on load)."""
        a = self.args
        if self.kind == "fixed":
            return [a["value"]]
        if self.kind in ("choice", "grid"):
            return list(a["values"])
        if self.kind == "uniform":
            return [a["low"], a["high"]]
        if self.kind == "normal":
            return [a.get("low", a["mean"] - 4 * a["std"]), a.get("high", a["mean"] + 4 * a["std"])]
        return [a["median"] * math.exp(-4 * a["sigma"]), a["median"] * math.exp(4 * a["sigma"])]

    def draw(self, rng: np.random.Generator) -> Any:
        a = self.args
        if self.kind == "fixed":
            return a["value"]
        if self.kind == "uniform":
            return float(rng.uniform(a["low"], a["high"]))
        if self.kind == "normal":
            lo, hi = a.get("low", -math.inf), a.get("high", math.inf)
            for _ in range(1000):
                v = float(rng.normal(a["mean"], a["std"]))
                if lo <= v <= hi:
                    return v
            raise CampaignError(f"{self.key}: no draw of normal({a['mean']:g}, {a['std']:g}) in [{lo:g}, {hi:g}]")
        if self.kind == "lognormal":
            return float(a["median"] * math.exp(a["sigma"] * rng.standard_normal()))
        if self.kind == "choice":
            w = a.get("weights")
            p = None if w is None else np.asarray(w, float) / float(np.sum(w))
            return _plain(a["values"][int(rng.choice(len(a["values"]), p=p))])
        raise AssertionError(self.kind)  # grids are walked, not drawn (variant_values)


def _plain(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def run_id(index: int, governor: str) -> str:
    """The run of variant ``index`` by ``governor``: ``00017-DOLMMPC`` (stable across resumes).

    Parameters
    ----------
    index : int
        the variant.
    governor : str
        the governor's name.

    Returns
    -------
    str
        the run id.
    """
    return f"{index:05d}-{governor}"


def parse_run_id(rid: str) -> tuple[int, str]:
    """The variant and governor of a run id (:func:`run_id`'s inverse).

    Parameters
    ----------
    rid : str
        ``INDEX-GOVERNOR``.

    Returns
    -------
    tuple
        (variant index, governor).

    Raises
    ------
    CampaignError
        not a run id.
    """
    head, sep, gov = rid.partition("-")
    if not sep or not head.isdigit() or not gov:
        raise CampaignError(f"run id {rid!r}: expected INDEX-GOVERNOR, e.g. 00017-DOLMMPC")
    return int(head), gov


# --------------------------------------------------------------------------- the draws --
def _key_seed(key: str) -> int:
    return zlib.crc32(key.encode())


def run_seed(master: int, index: int) -> int:
    """The noise seed of variant ``index`` (the plant's noise and the bus's faults).

    Derived from the master seed and the index alone (:class:`numpy.random.SeedSequence`), 31 bits.

    Parameters
    ----------
    master : int
        the campaign's seed.
    index : int
        the variant.

    Returns
    -------
    int
        the seed.
    """
    return int(np.random.SeedSequence([master, index, 0]).generate_state(1)[0] & 0x7FFFFFFF)


def variant_values(spec: CampaignSpec, index: int) -> dict[str, dict[str, Any]]:
    """The drawn value of every key of the spread for variant ``index``.

    Each key draws from its own stream (master seed, index, the key's name); the grids walk their
    full factorial in file order (the first grid fastest).

    Parameters
    ----------
    spec : CampaignSpec
        the campaign.
    index : int
        the variant.

    Returns
    -------
    dict
        group -> key -> value.
    """
    out: dict[str, dict[str, Any]] = {}
    radix = index
    for group, ds in spec.dists.items():
        vals: dict[str, Any] = {}
        for key, d in ds.items():
            if d.kind == "grid":
                n = len(d.args["values"])
                vals[key] = _plain(d.args["values"][radix % n])
                radix //= n
            elif d.kind == "fixed":
                vals[key] = d.args["value"]
            else:
                rng = np.random.default_rng(np.random.SeedSequence([spec.seed, index, _key_seed(f"{group}.{key}")]))
                vals[key] = d.draw(rng)
        out[group] = vals
    return out


def _fail(source: str, msg: str) -> "CampaignError":
    return CampaignError(f"{source}: {msg}")


def value_type(values: list[Any]) -> str | None:
    """The one type of a key's values: ``bool``, ``int``, ``float`` (numbers, ints among them) or
    ``str``; None when they mix these (or hold anything else)."""
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if any(isinstance(v, bool) for v in values):
        return None
    if all(isinstance(v, int) for v in values):
        return "int"
    if all(isinstance(v, (int, float)) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return None


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_dist(source: str, key: str, raw: Any) -> Dist:
    """One value of the spread (a bare value is fixed); validates the distribution's arguments."""
    if not isinstance(raw, dict):
        raw = {"dist": "fixed", "value": raw}
    kind = raw.get("dist")
    if kind not in DISTRIBUTIONS:
        raise _fail(source, f"{key}: dist = {kind!r}; allowed: {', '.join(DISTRIBUTIONS)}")
    args = {k: v for k, v in raw.items() if k != "dist"}
    extra = sorted(set(args) - DISTRIBUTIONS[kind])
    missing = sorted(REQUIRED[kind] - set(args))
    if extra or missing:
        raise _fail(source, f"{key}: a {kind} distribution takes {', '.join(sorted(DISTRIBUTIONS[kind]))}"
                    + (f"; unknown: {', '.join(extra)}" if extra else "") + (f"; missing: {', '.join(missing)}" if missing else ""))
    if kind in ("uniform", "normal", "lognormal"):
        for k, v in args.items():
            if not _is_number(v):
                raise _fail(source, f"{key}: {k} = {v!r} must be a finite number")
    if kind == "uniform" and not args["low"] < args["high"]:
        raise _fail(source, f"{key}: uniform low = {args['low']:g} must be below high = {args['high']:g}")
    if kind == "normal":
        if not args["std"] > 0:
            raise _fail(source, f"{key}: normal std = {args['std']:g} must be > 0")
        if args.get("low", -math.inf) >= args.get("high", math.inf):
            raise _fail(source, f"{key}: normal low must be below high")
    if kind == "lognormal" and not (args["median"] > 0 and args["sigma"] > 0):
        raise _fail(source, f"{key}: lognormal median and sigma must be > 0")
    if kind in ("choice", "grid"):
        vals = args["values"]
        if not isinstance(vals, list) or not vals:
            raise _fail(source, f"{key}: {kind} values must be a non-empty list")
        w = args.get("weights")
        if w is not None and (not isinstance(w, list) or len(w) != len(vals) or not all(_is_number(x) and x >= 0 for x in w)
                              or sum(w) <= 0):
            raise _fail(source, f"{key}: weights must be as many non-negative numbers as values, not all 0")
    d = Dist(key, kind, args)
    if value_type(d.bounds()) is None:  # one column of one type in the results (hil.campaign.results)
        raise _fail(source, f"{key}: {d.bounds()!r}: the values of a key are of one type: numbers, booleans "
                    "(true, false) or strings")
    return d
