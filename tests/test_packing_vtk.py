"""VTU output: spheres as vertices with point data, contacts as lines with cell data, read back."""
from __future__ import annotations

import base64
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from thermoopt.packing.vtk import write_vtu

X = np.array([[0.5e-3, 1e-3, 1e-3], [3.4e-3, 1e-3, 1e-3], [2e-3, 1e-3, 3e-3]])
RADII = np.full(3, 1e-3)
T = np.array([300.0, 310.0, None], dtype=object)  # a rattler has no temperature
U = np.array([[0, 0, 1e-6], [0, 0, 2e-6], [0, 0, 3e-6]])
CI, CJ = [0, 0, 1, 2], [1, -1, -2, -3]
FORCE, HEAT = [1.0, 2.0, 3.0, 4.0], [0.1, -0.2, 0.3, 0.0]
BOX = (4e-3, 2e-3, 4e-3)


def parse(path):
    """Arrays of a binary inline VTU, by section and name, decoded with the standard library only."""
    root = ET.parse(path).getroot()
    assert root.get("type") == "UnstructuredGrid" and root.get("header_type") == "UInt32"
    types = {"Float64": "<f8", "Int64": "<i8", "UInt8": "u1"}
    out = {}
    piece = root.find("UnstructuredGrid/Piece")
    for section in ("PointData", "CellData", "Points", "Cells"):
        for da in piece.find(section):
            raw = base64.b64decode(da.text.strip())
            size = int(np.frombuffer(raw[:4], "<u4")[0])
            values = np.frombuffer(raw[4:], types[da.get("type")])
            assert values.nbytes == size
            comps = int(da.get("NumberOfComponents", "1"))
            out[(section, da.get("Name"))] = values.reshape(-1, comps) if comps > 1 else values
    return int(piece.get("NumberOfPoints")), int(piece.get("NumberOfCells")), out


def test_vtu_read_back_with_the_standard_library(tmp_path):
    path = tmp_path / "p.vtu"
    write_vtu(path, X, RADII, {"T": T, "displacement": U}, CI, CJ, {"force": FORCE, "heat": HEAT}, box=BOX)
    n_points, n_cells, a = parse(path)
    assert n_points == 3 + 4 and n_cells == 3 + 4  # 3 wall points, 1 periodic image of sphere 1 beside sphere 0
    points = a[("Points", "Points")]
    np.testing.assert_array_equal(points[:3], X)
    np.testing.assert_allclose(a[("PointData", "radius")], [1e-3] * 3 + [0] * 4)
    np.testing.assert_array_equal(a[("PointData", "T")][:2], [300.0, 310.0])
    assert np.isnan(a[("PointData", "T")][2])
    np.testing.assert_array_equal(a[("PointData", "displacement")][:3], U)
    assert list(a[("Cells", "types")]) == [1, 1, 1, 3, 3, 3, 3]
    conn, offsets = a[("Cells", "connectivity")], a[("Cells", "offsets")]
    lines = [tuple(conn[o - 2:o]) for o in offsets[3:]]
    particle = a[("PointData", "particle")]
    ends = [particle[b] for _, b in lines]
    assert ends == [1, -1, -2, -3] and [a for a, _ in lines] == [0, 0, 1, 2]
    image = points[lines[0][1]]  # sphere 1 seen from sphere 0 through the periodic side
    np.testing.assert_allclose(image, X[1] - [BOX[0], 0, 0])
    np.testing.assert_allclose(points[lines[1][1]], [X[0, 0], X[0, 1], 0.0])     # on the cold wall
    np.testing.assert_allclose(points[lines[2][1]], [X[1, 0], X[1, 1], BOX[2]])  # on the hot wall
    np.testing.assert_allclose(points[lines[3][1]], [X[2, 0], 0.0, X[2, 2]])     # nearest side wall: y = 0
    np.testing.assert_array_equal(a[("CellData", "force")][3:], FORCE)
    np.testing.assert_array_equal(a[("CellData", "heat")][3:], HEAT)
    assert np.isnan(a[("CellData", "force")][:3]).all()
    assert list(a[("CellData", "kind")]) == [0, 0, 0, 1, 2, 2, 2]
    assert list(a[("CellData", "j")][3:]) == CJ


def test_vtu_read_back_with_meshio(tmp_path):
    meshio = pytest.importorskip("meshio")
    path = tmp_path / "p.vtu"
    write_vtu(path, X, RADII, {"T": T, "displacement": U}, CI, CJ, {"force": FORCE, "heat": HEAT})
    mesh = meshio.read(path)
    assert [c.type for c in mesh.cells] == ["vertex", "line"]
    assert len(mesh.cells[1].data) == 4
    np.testing.assert_array_equal(mesh.cell_data["force"][1].ravel(), FORCE)
    np.testing.assert_allclose(mesh.point_data["displacement"][:3], U)
    # without a box, wall contacts end on the sphere surface
    np.testing.assert_allclose(mesh.points[mesh.cells[1].data[1, 1]], X[0] - [0, 0, 1e-3])


def test_vtu_without_contacts_and_bad_shapes(tmp_path):
    path = tmp_path / "q.vtu"
    write_vtu(path, X, RADII, {"T": [1.0, 2.0, 3.0]}, [], [], {})
    n_points, n_cells, _ = parse(path)
    assert (n_points, n_cells) == (3, 3)
    with pytest.raises(ValueError, match="T"):
        write_vtu(path, X, RADII, {"T": [1.0, 2.0]}, [], [], {})
    with pytest.raises(ValueError, match="walls"):
        write_vtu(path, X, RADII, {}, [0], [-7], {})


def test_vtu_read_back_by_vtk_itself(tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    path = tmp_path / "p.vtu"
    write_vtu(path, X, RADII, {"T": T, "displacement": U}, CI, CJ, {"force": FORCE, "heat": HEAT}, box=BOX)
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    assert (grid.GetNumberOfPoints(), grid.GetNumberOfCells()) == (7, 7)
    T_read = vtk_to_numpy(grid.GetPointData().GetArray("T"))
    assert T_read[1] == 310.0 and np.isnan(T_read[2])  # NaN survives: the reason for binary arrays
    np.testing.assert_array_equal(vtk_to_numpy(grid.GetCellData().GetArray("force"))[3:], FORCE)
    line = grid.GetCell(4)
    assert [line.GetPointId(k) for k in range(2)] == [0, 4]
