"""The demos are scripts, not a package: the tests load them as modules from here."""

import importlib.util
import sys
from pathlib import Path

DEMOS = Path(__file__).resolve().parents[1] / "demos"


def load_demo(name: str):
    """``demos/NAME.py`` as a module, loaded once per session and registered in ``sys.modules``
    as ``demo_NAME`` (the demos' dataclasses look their module up there)."""
    key = f"demo_{name}"
    if key not in sys.modules:
        spec = importlib.util.spec_from_file_location(key, DEMOS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module
        spec.loader.exec_module(module)
    return sys.modules[key]
