"""Bed files: a deposit made once, read by every later run of the same bed.

A bed file (HDF5) holds the settled grains (centres ``x`` [m], radii ``r`` [m], ``material``)
and, as a JSON attribute, the settings that made them, flat: ``dim``, ``box.lower``,
``box.upper`` [m], ``gravity`` [m/s^2] and every field of ``grains.generation`` (the file's
own name aside), ``grains.contact``, ``grains.plates`` and the generated material. A run
that finds the file reads it, after checking those settings against its own
(``BedFileError`` names those that differ); a run that does not find it makes the deposit and
writes the file under a temporary name, then links it into place, so that a reader sees all of
it or none and an existing file is never replaced. The Gauss-Seidel settings of the deposit are
recorded (``made_with``), not checked: a run may solve its contacts otherwise than the deposit
did.
"""

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from grains.config import PlatesConfig

#: the HDF5 attribute that marks a bed file, and its layout's version
FORMAT = "sparge bed file 1"


class BedFileError(ValueError):
    """A bed file that this scene cannot use (unreadable, or made for another bed)."""


def bed_settings(config, lower, upper, gravity) -> dict:
    """The settings a bed of ``config`` (``grains.GrainsConfig``) deposited in the box
    [lower, upper] under ``gravity`` depends on, flat and JSON-ready."""
    generation = dataclasses.asdict(config.generation)
    generation.pop("bed_file", None)
    settings = {
        "dim": len(lower),
        "box.lower": [float(v) for v in lower],
        "box.upper": [float(v) for v in upper],
        "gravity": [float(v) for v in gravity],
    }
    settings |= {f"grains.generation.{k}": v for k, v in generation.items()}
    settings |= {f"grains.contact.{k}": v for k, v in dataclasses.asdict(config.contact).items()}
    # plates without friction are no plates, whatever their other settings
    plates = config.plates if config.plates.active else PlatesConfig()
    settings |= {f"grains.plates.{k}": v for k, v in dataclasses.asdict(plates).items()}
    material = config.materials[config.generation.material]
    settings |= {f"grains.material.{k}": v for k, v in dataclasses.asdict(material).items()}
    return json.loads(json.dumps(settings))  # tuples as lists, as the file has them


def check_bed_file(path, settings: dict) -> None:
    """``BedFileError`` unless ``path`` is a readable bed file made with ``settings``."""
    _read(path, settings)


def read_bed(path, settings: dict):
    """(x, r, material) of the bed file at ``path``, checked against ``settings``."""
    return _read(path, settings, arrays=True)


def write_bed(path, x, r, material, settings: dict, made_with: dict | None = None) -> bool:
    """Write the bed file ``path`` (its folder made); False, writing nothing, when a file of
    that name exists (another run made it first)."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        return False
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with h5py.File(temporary, "w") as file:
        file.attrs["format"] = FORMAT
        file.attrs["settings"] = json.dumps(settings)
        file.attrs["made_with"] = json.dumps(made_with or {})
        file.create_dataset("x", data=np.asarray(x, dtype=np.float64)).attrs["units"] = "m"
        file.create_dataset("r", data=np.asarray(r, dtype=np.float64)).attrs["units"] = "m"
        file.create_dataset("material", data=np.asarray(material, dtype=np.int32))
    with open(temporary, "rb") as file:
        os.fsync(file.fileno())
    try:
        os.link(temporary, path)  # fails if the name exists: never replaces a file
    except FileExistsError:
        return False
    finally:
        temporary.unlink()
    return True


def _read(path, settings: dict, arrays: bool = False):
    import h5py

    path = Path(path)
    try:
        with h5py.File(path, "r") as file:
            if file.attrs.get("format") != FORMAT:
                raise BedFileError(f"{str(path)!r} is not a bed file (no {FORMAT!r} mark)")
            stored = json.loads(file.attrs["settings"])
            # a file that records no deposit method holds a gravity deposit
            stored.setdefault("grains.generation.method", "gravity")
            # nor plate friction: a bed deposited without it
            for key, value in dataclasses.asdict(PlatesConfig()).items():
                stored.setdefault(f"grains.plates.{key}", value)
            _compare(path, stored, settings)
            if not arrays:
                return None
            x, r, material = file["x"][()], file["r"][()], file["material"][()]
    except BedFileError:
        raise
    except (OSError, KeyError, ValueError) as error:
        raise BedFileError(f"{str(path)!r} is not a readable bed file ({error})") from None
    n = settings["grains.generation.count"]
    if x.shape != (n, settings["dim"]) or r.shape != (n,) or material.shape != (n,):
        raise BedFileError(f"{str(path)!r} holds arrays of other shapes than {n} grains")
    return x, r, material


def _compare(path: Path, stored: dict, settings: dict) -> None:
    missing = [key for key in settings if key not in stored]
    if missing:
        raise BedFileError(f"{str(path)!r} does not record {', '.join(missing)}")
    differ = [key for key, value in settings.items() if stored[key] != value]
    if differ:
        theirs = ", ".join(f"{key} = {stored[key]!r}" for key in differ)
        ours = ", ".join(f"{key} = {settings[key]!r}" for key in differ)
        raise BedFileError(
            f"{str(path)!r} was made with {theirs}; this scene has {ours}: name another "
            "grains.generation.bed_file for this bed"
        )
