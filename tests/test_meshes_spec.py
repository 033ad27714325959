"""MeshSpec validation: every bad value names its field first; inlet names and defaults."""

import pytest

from meshes import BandSpec, InletSpec, MeshSpec


def test_defaults_are_valid_and_resolved():
    spec = MeshSpec(inlets=(InletSpec(),), bands=(BandSpec(),))
    assert spec.lower == (0.0, 0.0) and spec.upper == (0.1, 0.1)
    assert spec.inlet_center(0) == (0.05,)
    assert spec.inlet_cell_size(0) == pytest.approx(min(spec.cell_size, 1e-3) / 4)
    spec3 = MeshSpec(dim=3, size=(0.1, 0.2, 0.3), origin=(1.0, 2.0, 3.0), inlets=(InletSpec(),))
    assert spec3.inlet_center(0) == (1.05, 3.15)  # (x, z): y is vertical
    assert spec3.upper == (1.1, 2.2, 3.3)


def test_inlet_names_are_numbered_unless_given():
    spec = MeshSpec(
        inlets=(
            InletSpec(center=(0.01,)),
            InletSpec(center=(0.03,), name="jet"),
            InletSpec(center=(0.05,)),
            InletSpec(center=(0.07,)),
        )
    )
    assert spec.inlet_names == ("inlet", "jet", "inlet_2", "inlet_3")


def test_touching_inlets_and_corner_inlets_are_allowed_in_2d():
    spec = MeshSpec(
        inlets=(InletSpec(center=(0.0005,), width=1e-3), InletSpec(center=(0.0015,), width=1e-3))
    )
    assert spec.inlet_names == ("inlet", "inlet_2")


@pytest.mark.parametrize(
    ("kwargs", "start"),
    [
        ({"dim": 4}, "dim:"),
        ({"dim": 3}, "size:"),  # default size has two entries
        ({"size": (0.1, -0.1)}, "size:"),
        ({"size": (0.1, 0.0)}, "size:"),
        ({"origin": (0.0,)}, "origin:"),
        ({"cell_size": 0.0}, "cell_size:"),
        ({"inlets": (InletSpec(center=(0.0,)),)}, "inlets[0].center:"),  # half outside
        ({"inlets": (InletSpec(center=(0.2,)),)}, "inlets[0].center:"),  # outside
        ({"inlets": (InletSpec(width=0.2),)}, "inlets[0].width:"),  # wider than the bottom
        ({"inlets": (InletSpec(center=(0.05, 0.05)),)}, "inlets[0].center:"),  # 3D center in 2D
        (
            {"inlets": (InletSpec(center=(0.05,)), InletSpec(center=(0.0505,)))},
            "inlets[1].center:",
        ),  # overlap
        ({"inlets": (InletSpec(name="top"),)}, "inlets[0].name:"),
        (
            {"inlets": (InletSpec(center=(0.01,), name="a"), InletSpec(center=(0.05,), name="a"))},
            "inlets[1].name:",
        ),
        ({"inlets": (InletSpec(cell_size=2e-3),)}, "inlets[0].cell_size:"),  # > width
        ({"bands": (BandSpec(y_min=0.05, y_max=0.2),)}, "bands[0].y_min:"),
        ({"bands": (BandSpec(cell_size=1.0),)}, "bands[0].cell_size:"),  # coarser than mesh
        ({"levels": (0.0,)}, "levels:"),  # on the bottom
        ({"levels": (0.05, 0.2)}, "levels:"),  # above the top
        ({"levels": (0.06, 0.05)}, "levels:"),  # decreasing
        ({"levels": (float("nan"),)}, "levels:"),
        ({"file": "a.msh", "levels": (0.05,)}, "file:"),
        ({"file": "a.msh", "inlets": (InletSpec(),)}, "file:"),
        ({"file": ""}, "file:"),
    ],
)
def test_bad_values_name_their_field(kwargs, start):
    with pytest.raises(ValueError) as error:
        MeshSpec(**kwargs)
    assert str(error.value).startswith(start), str(error.value)


@pytest.mark.parametrize(
    ("kwargs", "start"),
    [
        ({"center": (0.05, 0.05), "width": 0.2}, "inlets[0].width:"),
        ({"center": (0.05,)}, "inlets[0].center:"),  # 2D center in 3D
        ({"center": (0.0005, 0.05)}, "inlets[0].center:"),  # touches the left edge
    ],
)
def test_bad_3d_inlets_name_their_field(kwargs, start):
    with pytest.raises(ValueError) as error:
        MeshSpec(dim=3, size=(0.1, 0.1, 0.1), inlets=(InletSpec(**kwargs),))
    assert str(error.value).startswith(start), str(error.value)


def test_3d_inlets_may_not_touch():
    touching = (InletSpec(center=(0.05, 0.05)), InletSpec(center=(0.051, 0.05)))
    with pytest.raises(ValueError, match=r"^inlets\[1\]\.center:.*overlaps"):
        MeshSpec(dim=3, size=(0.1, 0.1, 0.1), inlets=touching)


@pytest.mark.parametrize(
    ("cls", "kwargs", "start"),
    [
        (InletSpec, {"width": 0.0}, "width:"),
        (InletSpec, {"name": "in let"}, "name:"),
        (InletSpec, {"growth": -1.0}, "growth:"),
        (InletSpec, {"cell_size": 0.0}, "cell_size:"),
        (BandSpec, {"y_min": 0.02, "y_max": 0.01}, "y_max:"),
        (BandSpec, {"cell_size": -1.0}, "cell_size:"),
    ],
)
def test_bad_parts_name_their_field(cls, kwargs, start):
    with pytest.raises(ValueError) as error:
        cls(**kwargs)
    assert str(error.value).startswith(start), str(error.value)


def test_a_file_spec_needs_only_its_dimension():
    spec = MeshSpec(dim=3, file="bed.msh")
    assert spec.file == "bed.msh" and spec.dim == 3
