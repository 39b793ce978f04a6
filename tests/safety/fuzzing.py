"""Hypothesis strategies shared by the fuzz tests: weird values and mutations of valid dicts."""
from __future__ import annotations

import copy
import json
import math
from typing import Any

from hypothesis import strategies as st

WEIRD = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**20, max_value=10**20),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([math.nan, math.inf, -math.inf, -0.0, 1e308, -1e-308]),
    st.text(max_size=12), st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
    st.lists(st.integers(-5, 5), max_size=4), st.dictionaries(st.text(max_size=6), st.integers(-3, 3), max_size=3),
    st.lists(st.lists(st.floats(-10, 10), max_size=4), max_size=3),
)


def paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (tuple of keys / indices) into a nest of dicts and lists, the root included."""
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += paths(v, prefix + (i,))
    return out


def _parent(obj: Any, path: tuple) -> Any:
    for k in path[:-1]:
        obj = obj[k]
    return obj


@st.composite
def mutated(draw: Any, base: dict, max_mutations: int = 3) -> dict:
    """`base` with 1..max_mutations random edits: replace, delete, add an unknown key, retype."""
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, max_mutations))):
        ps = [p for p in paths(data) if p]
        if not ps:
            break
        path = draw(st.sampled_from(ps))
        parent = _parent(data, path)
        op = draw(st.sampled_from(["replace", "replace", "delete", "add", "wrap"]))
        key = path[-1]
        try:
            if op == "replace":
                parent[key] = draw(WEIRD)
            elif op == "delete":
                del parent[key]
            elif op == "add":
                target = parent[key] if isinstance(parent[key], dict) else parent
                if isinstance(target, dict):
                    target[draw(st.text(min_size=1, max_size=8))] = draw(WEIRD)
            else:
                parent[key] = [parent[key]] if draw(st.booleans()) else {"x": parent[key]}
        except (IndexError, KeyError, TypeError):
            pass
    return data


def sample_value(tp: Any) -> Any:
    """A plausible valid JSON value for a message field type hint."""
    import types
    from typing import Literal, Union, get_args, get_origin

    origin = get_origin(tp)
    if tp is float:
        return 1.5
    if tp is int:
        return 2
    if tp is bool:
        return True
    if tp is str:
        return "cf1"
    if tp is Any:
        return 1
    if origin is Literal:
        return get_args(tp)[0]
    if origin is list:
        inner = get_args(tp)[0]
        return [sample_value(inner) for _ in range(3)]
    if origin is dict:
        return {"k": sample_value(get_args(tp)[1])}
    if origin in (Union, types.UnionType):
        return sample_value(get_args(tp)[0])
    raise TypeError(tp)


def valid_message_dict(cls: type) -> dict:
    import dataclasses
    from typing import get_type_hints

    from groundstation.bus import messages
    hints = get_type_hints(cls)
    d = {"type": messages.type_name(cls), "v": messages.SCHEMA_VERSION}
    for f in dataclasses.fields(cls):
        d[f.name] = sample_value(hints[f.name])
    return d


def to_json(obj: Any) -> str:
    """JSON with NaN / Infinity tokens allowed (what a hostile peer may send)."""
    return json.dumps(obj, allow_nan=True)


def to_toml(data: dict) -> str:
    """A tiny TOML writer (inline tables), enough to put mutated dicts into files."""
    def val(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            if math.isnan(v):
                return "nan"
            if math.isinf(v):
                return "inf" if v > 0 else "-inf"
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v if x is not None) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(str(k))} = {val(x)}" for k, x in v.items() if x is not None) + "}"
        return json.dumps(str(v))
    return "".join(f"{json.dumps(str(k))} = {val(v)}\n" for k, v in data.items() if v is not None)
