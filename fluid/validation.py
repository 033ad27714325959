"""What every configuration dataclass of sparge uses (``fluid``, ``coupling``; ``grains``, which
imports nothing of sparge's, keeps a copy of ``check``): one error style, one hash."""

import dataclasses


def check(name: str, ok: bool, allowed: str, value) -> None:
    """Raise ``ValueError("NAME: must be ALLOWED (got VALUE)")`` unless ``ok``."""
    if not ok:
        raise ValueError(f"{name}: must be {allowed} (got {value!r})")


def _frozen(value):
    if isinstance(value, dict):
        return tuple(sorted((key, _frozen(item)) for key, item in value.items()))
    if isinstance(value, list | tuple):
        return tuple(_frozen(item) for item in value)
    return value


def hash_fields(config) -> int:
    """The hash of a frozen dataclass from all its fields, dicts (unhashable) as sorted items:
    ``__hash__ = hash_fields`` in the class body."""
    return hash(tuple(_frozen(getattr(config, f.name)) for f in dataclasses.fields(config)))
