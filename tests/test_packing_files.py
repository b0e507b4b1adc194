"""Packing files: CSV and LAMMPS/LIGGGHTS dumps read into a Packing; bad input is one line naming file and row."""
from __future__ import annotations

import numpy as np
import pytest

from thermoopt.errors import InvalidScene
from thermoopt.materials import LIBRARY, Material
from thermoopt.packing.files import OVERLAP_BOUND, read, read_csv, read_dump

R = 1.0e-3
BOX = [4e-3, 2e-3, 2e-3]  # two touching spheres side by side, touching both walls
GOOD = "x,y,z,radius\n0.001,0.001,0.001,0.001\n0.003,0.001,0.001,0.001\n"


def write(tmp_path, name, text, encoding="utf-8"):
    path = tmp_path / name
    path.write_text(text, encoding=encoding)
    return path


def error(func, *args, **kwargs) -> str:
    with pytest.raises(InvalidScene) as info:
        func(*args, **kwargs)
    text = str(info.value)
    assert "\n" not in text
    return text


# ------------------------------------------------------------------ CSV
def test_csv_reads_columns_in_any_order_with_comments_bom_and_extra_columns(tmp_path):
    path = write(tmp_path, "s.csv", "\ufeff# made by hand\nRadius, id, Z, x, y\n1e-3, 7, 1e-3, 1e-3, 1e-3\n"
                                    "1e-3, 8, 1e-3, 3e-3, 1e-3\n")
    p = read_csv(path, BOX, None, "SS304")
    assert p.n == 2 and p.dim == 3 and p.sides == "periodic"
    np.testing.assert_allclose(p.centres, [[1e-3, 1e-3, 1e-3], [3e-3, 1e-3, 1e-3]])
    assert p.materials == (LIBRARY["SS304"],) and list(p.material) == [0, 0]
    assert (p.Lx, p.Ly, p.H0) == tuple(BOX)


def test_csv_materials_from_library_and_scene_table(tmp_path):
    steel = Material(E=2e11, nu=0.3, k=20.0, alpha=1e-5, name="steel")
    path = write(tmp_path, "m.csv", "x,y,z,radius,material\n1e-3,1e-3,1e-3,1e-3,steel\n3e-3,1e-3,1e-3,1e-3,aluminium\n")
    p = read_csv(path, BOX, {"Steel": steel}, None)
    assert p.materials == (steel, LIBRARY["Al"])
    assert list(p.material) == [0, 1]
    text = error(read_csv, path, BOX, None, None)
    assert "m.csv" in text and "row 1 (line 2)" in text and "steel" in text


def test_csv_two_d_box_and_wrapping(tmp_path):
    path = write(tmp_path, "l.csv", "x,y,z,radius\n-0.001,0,0.001,0.001\n0.001,0,0.001,0.001\n")
    p = read_csv(path, [4e-3, 0.0, 2e-3], None, "Al")
    assert p.dim == 2 and p.Ly == pytest.approx(2 * R)
    assert p.centres[0, 0] == pytest.approx(3e-3)  # wrapped into the period
    bad = write(tmp_path, "l2.csv", "x,y,z,radius\n0.001,0,0.001,0.001\n0.003,0.0005,0.001,0.001\n")
    text = error(read_csv, bad, [4e-3, 0.0, 2e-3], None, "Al")
    assert "l2.csv" in text and "row 2 (line 3)" in text and "y" in text


def test_read_dispatches_and_takes_the_box_from_write_csv_comment(tmp_path):
    path = write(tmp_path, "c.csv", f"# box = [{BOX[0]!r}, {BOX[1]!r}, {BOX[2]!r}]  # m; sides = walls\n" + GOOD)
    p = read(path, default_material="SS304")
    assert p.sides == "walls" and p.H0 == BOX[2]
    assert error(read, write(tmp_path, "nobox.csv", GOOD), default_material="SS304").count("packing.box")


@pytest.mark.parametrize("text, row, words", [
    ("", None, "empty"),
    ("# nothing\n", None, "only comments"),
    ("x,y,z\n0.001,0.001,0.001\n", "line 1", "radius"),
    ("x,y,z,radius\n", None, "no rows"),
    (GOOD + "0.001,0.001,nan,0.001\n", "row 3 (line 4)", "nan"),
    (GOOD + "0.001,0.001,abc,0.001\n", "row 3 (line 4)", "'abc' is not a number"),
    (GOOD + "0.001,0.001,,0.001\n", "row 3 (line 4)", "empty value"),
    (GOOD + "0.001,0.001\n", "row 3 (line 4)", "2 values"),
    ("x,y,z,radius\n0.001,0.001,0.001,-1e-3\n", "row 1 (line 2)", "not > 0"),
    ("x,y,z,radius\n0.001,0.001,0.001,0\n", "row 1 (line 2)", "not > 0"),
    ("x,y,z,radius\n0.001,0.001,0.0025,0.001\n", "row 1 (line 2)", "outside the box"),
    ("x,y,z,radius\n0.001,0.001,0.0008,0.001\n", "row 1 (line 2)", "cold wall"),
    ("x,y,z,radius\n0.001,0.001,0.0012,0.001\n", "row 1 (line 2)", "hot wall"),
    ("x,y,z,radius\n0.001,0.001,0.001,0.001\n0.003,0.001,0.001,0.001\n0.0015,0.0015,0.001,0.0001\n",
     "row 1 (line 2) and row 3 (line 4)", "overlap"),
])
def test_csv_bad_input_is_one_line_naming_file_and_row(tmp_path, text, row, words):
    path = write(tmp_path, "bad.csv", text)
    message = error(read_csv, path, BOX, None, "SS304")
    assert message.startswith(f"{path}: ")
    if row:
        assert row in message
    assert words in message


def test_overlap_bound_is_the_documented_one(tmp_path):
    below = 2 * R - 0.9 * OVERLAP_BOUND * R   # overlap 0.9 of the bound: a contact, kept
    above = 2 * R - 1.1 * OVERLAP_BOUND * R
    for gap, ok in ((below, True), (above, False)):
        path = write(tmp_path, "o.csv", f"x,y,z,radius\n0.001,0.001,0.001,0.001\n{0.001 + gap!r},0.001,0.001,0.001\n")
        if ok:
            assert read_csv(path, [5e-3, 2e-3, 2e-3], None, "SS304").n == 2
        else:
            assert "rows" not in (m := error(read_csv, path, [5e-3, 2e-3, 2e-3], None, "SS304")) and "row 2" in m


def test_periodic_overlap_through_the_side_is_found(tmp_path):
    path = write(tmp_path, "p.csv", "x,y,z,radius\n0.0002,0.001,0.001,0.001\n0.0038,0.001,0.001,0.001\n")
    assert "overlap" in error(read_csv, path, BOX, None, "SS304")
    assert "side wall" in error(read_csv, path, BOX, None, "SS304", sides="walls")


def test_side_walls_bound_the_centres(tmp_path):
    path = write(tmp_path, "w.csv", "x,y,z,radius\n0.001,0.001,0.001,0.001\n0.0045,0.001,0.001,0.001\n")
    message = error(read_csv, path, BOX, None, "SS304", sides="walls")
    assert "row 2 (line 3)" in message and "outside the side walls" in message


def test_file_size_bound_bom_and_binary(tmp_path):
    path = write(tmp_path, "big.csv", GOOD)
    assert "above the bound" in error(read_csv, path, BOX, None, "SS304", max_bytes=10)
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"x,y,z,radius\n\xff\xfe\x00\n")
    assert "line 2" in error(read_csv, binary, BOX, None, "SS304")
    assert "cannot read" in error(read_csv, tmp_path / "missing.csv", BOX, None, "SS304")


def test_missing_material_without_default(tmp_path):
    message = error(read_csv, write(tmp_path, "n.csv", GOOD), BOX, None, None)
    assert "row 1 (line 2)" in message and "no material" in message


@pytest.mark.parametrize("box", [[1e-3, 1e-3], [0, 1e-3, 1e-3], [1e-3, -1, 1e-3], "abc", [1e-3, 1e-3, float("nan")]])
def test_bad_box(tmp_path, box):
    assert "packing.box" in error(read_csv, write(tmp_path, "b.csv", GOOD), box, None, "SS304")


# ------------------------------------------------------------------ dumps
def snapshot(step, atoms, columns="id type x y z radius", flags="pp pp ff",
             bounds=((0, 4e-3), (0, 2e-3), (0, 2e-3)), count=None):
    lines = ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(atoms) if count is None else count),
             f"ITEM: BOX BOUNDS {flags}"] + [f"{lo!r} {hi!r}" for lo, hi in bounds]
    lines += [f"ITEM: ATOMS {columns}"] + [" ".join(map(str, a)) for a in atoms]
    return "\n".join(lines) + "\n"


TWO = [(2, 1, 3e-3, 1e-3, 1e-3, 1e-3), (1, 2, 1e-3, 1e-3, 1e-3, 1e-3)]  # shuffled ids


def test_dump_last_snapshot_sorted_by_id_with_types(tmp_path):
    first = snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3, 1e-3)])
    path = write(tmp_path, "run.dump", first + snapshot(1000, TWO))
    p = read_dump(path, {1: "SS304", 2: "Al"}, None)
    assert p.n == 2 and p.sides == "periodic" and p.dim == 3
    np.testing.assert_allclose(p.centres[:, 0], [1e-3, 3e-3])   # id 1 first
    assert [p.materials[m].name for m in p.material] == ["Al", "SS304"]
    assert (p.Lx, p.Ly, p.H0) == (4e-3, 2e-3, 2e-3)


def test_dump_any_column_order_extra_columns_scaled_and_diameter(tmp_path):
    atoms = [(5.0, 0.75, 1e-3 * 2, 2, 0.25, 0.5, 0.5, 1e-3), (-5.0, 0.25, 1e-3 * 2, 1, 0.75, 0.5, 0.5, 1e-3)]
    path = write(tmp_path, "s.lammpstrj", snapshot(3, atoms, columns="vx xs diameter id fx ys zs omegax",
                                                   flags="ff ff ff"))
    p = read(path, materials=["SS304"], default_material="PTFE")
    assert p.sides == "walls"
    np.testing.assert_allclose(p.centres, [[1e-3, 1e-3, 1e-3], [3e-3, 1e-3, 1e-3]])
    np.testing.assert_allclose(p.radii, [1e-3, 1e-3])
    assert p.materials == (LIBRARY["PTFE"],)  # no type column: the default


def test_dump_origin_shift_shrink_wrapped_z_and_box_override(tmp_path):
    atoms = [(1, 1, 1e-3, 1e-3, 5e-3, 1e-3), (2, 1, 3e-3, 1e-3, 5e-3, 1e-3)]
    path = write(tmp_path, "w.dump", snapshot(0, atoms, flags="pp pp fs", bounds=((0, 4e-3), (0, 2e-3), (4e-3, 5e-3))))
    p = read_dump(path, None, "SS304")
    assert p.H0 == pytest.approx(2e-3) and p.centres[0, 2] == pytest.approx(1e-3)
    q = read_dump(path, None, "SS304", box=[4e-3, 2e-3, 3e-3])
    assert q.H0 == 3e-3 and q.centres[0, 2] == pytest.approx(1e-3)  # the dump's lower bound stays the origin


def test_lammps_two_d_dump_becomes_an_x_z_monolayer(tmp_path):
    atoms = [(1, 1, 1e-3, 1e-3, 0.0, 1e-3), (2, 1, 3e-3, 1e-3, 0.0, 1e-3)]
    path = write(tmp_path, "flat.dump", snapshot(0, atoms, flags="pp ff pp",
                                                  bounds=((0, 4e-3), (0, 2e-3), (-0.5, 0.5))))
    p = read_dump(path, None, "SS304")
    assert p.dim == 2 and p.Ly == pytest.approx(2e-3) and p.H0 == pytest.approx(2e-3)
    np.testing.assert_allclose(p.centres[:, 2], [1e-3, 1e-3])


@pytest.mark.parametrize("text, words", [
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3)], columns="id type x y z"), "without radii"),
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3)], columns="id type x y radius"), "no z column"),
    (snapshot(0, TWO, count=3), "lists 2 atoms, NUMBER OF ATOMS says 3"),
    (snapshot(0, TWO, flags="pp ff ff"), "both be periodic"),
    (snapshot(0, TWO, flags="pp pp pp"), "periodic in z"),
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3, 1e-3), (1, 1, 3e-3, 1e-3, 1e-3, 1e-3)]), "atom id 1 repeats"),
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3, "nan")]), "atom row 1 (line 10): radius = nan"),
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3, -1e-3)]), "atom id 1 (line 10): radius = -0.001 is not > 0"),
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3, 1e-3), (2, 1, 1.5e-3, 1e-3, 1e-3, 1e-3)]), "overlap"),
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 3e-3, 1e-3)]), "outside the box"),
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3, 1e-3)], count=0), "0 atoms"),
    ("ITEM: NUMBER OF ATOMS\n1\n", "no 'ITEM: TIMESTEP'"),
    ("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\n", "no 'ITEM: BOX BOUNDS' section"),
    (snapshot(0, [(1, 1, 1e-3, 1e-3, 1e-3, 1e-3)]).replace("pp pp ff", "xy xz yz pp pp ff"), "triclinic"),
])
def test_dump_bad_input_is_one_line_naming_the_file(tmp_path, text, words):
    path = write(tmp_path, "bad.dump", text)
    message = error(read_dump, path, None, "SS304")
    assert message.startswith(f"{path}: ") and words in message


def test_dump_type_without_material(tmp_path):
    path = write(tmp_path, "t.dump", snapshot(0, TWO))
    message = error(read_dump, path, {1: "SS304"}, None)
    assert "atom id 1" in message and "no material" in message
