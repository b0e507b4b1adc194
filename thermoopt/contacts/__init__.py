"""Contact laws as objects, and the registry that a scene's ``[model] contact`` names.

Adding a law: write a module here with a ``ContactLaw`` subclass (see
``base.py`` and ``hertz.py``) and add one entry to ``LAWS``. Every solver
takes the law from the model; the fast paths check its ``capabilities``.
"""
from __future__ import annotations

from ..errors import InvalidScene
from .base import ELASTIC, INVERTIBLE, POWER_LAW, ContactConstants, ContactLaw
from .hertz import Hertz
from .thornton_ning import ThorntonNing

#: The laws a scene may name, by their ``[model] contact`` value.
LAWS: dict[str, ContactLaw] = {"hertz": Hertz(), "thornton-ning": ThorntonNing()}

DEFAULT = "hertz"


def get(name: str | ContactLaw = DEFAULT, key: str = "model.contact") -> ContactLaw:
    """The law called ``name`` (any case); InvalidScene naming ``key`` and the choices otherwise."""
    if isinstance(name, ContactLaw):
        return name
    if isinstance(name, str) and name.strip().lower() in LAWS:
        return LAWS[name.strip().lower()]
    raise InvalidScene(f"{key} = {name!r} is not a contact law; allowed: {', '.join(LAWS)}", key=key)


__all__ = ["ContactLaw", "ContactConstants", "Hertz", "ThorntonNing", "LAWS", "DEFAULT", "get", "ELASTIC", "INVERTIBLE",
           "POWER_LAW"]
