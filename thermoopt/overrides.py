"""Scene overrides given on the command line (``--set KEY=VALUE`` and flags such as ``--method``).

One parser for every subcommand (solve, sweep, fit, study), so an error caused by an
override names the override as well as the file, the same way everywhere.
"""
from __future__ import annotations

from .errors import InvalidScene
from .scene import Scene, parse_value


def parse_sets(sets: list[str], example: str = "load.t_hot=900") -> dict:
    """{dotted key: value} of ``--set KEY=VALUE`` items; values are TOML (numbers, lists, tables, inf)."""
    overrides = {}
    for item in sets:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InvalidScene(f"--set {item!r}: expected KEY=VALUE, e.g. --set {example}", key="set")
        overrides[key.strip()] = parse_value(value.strip())
    return overrides


def apply(scene: Scene, sets: list[str], flags: dict | None = None, where: str | None = None) -> Scene:
    """``scene`` with the ``--set`` items and the given flags (dotted key -> text or None) applied.

    ``where`` names the scene in messages (default: its file).
    """
    overrides = parse_sets(sets)
    for key, value in (flags or {}).items():
        if value is not None:
            overrides[key] = parse_value(value)
    if not overrides:
        return scene
    try:
        return scene.replace(overrides)
    except InvalidScene as exc:
        culprit = [f"{k}={v}" for k, v in _given(sets, flags).items() if exc.key and exc.key.startswith(k)]
        where = where or scene.source or "the scene"
        where = f"{where} with --set {culprit[0]}" if culprit else f"{where} with its overrides"
        raise InvalidScene(exc.detail, key=exc.key, source=where) from None


def load_scene(path: str, sets: list[str], flags: dict | None = None) -> Scene:
    """The scene in ``path`` with ``--set KEY=VALUE`` overrides (and flag overrides) applied."""
    return apply(Scene.from_toml(path), sets, flags, where=path)


def _given(sets: list[str], flags: dict | None) -> dict:
    """The overrides as the user typed them (key -> text), for error messages."""
    out = {}
    for item in sets:
        key, _, value = item.partition("=")
        out[key.strip()] = value.strip()
    out.update({k: v for k, v in (flags or {}).items() if v is not None})
    return out
