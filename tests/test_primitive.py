"""The primitive-matrix file of thesis eq. 5.1: round trips, hand-written files, bad files."""

from collections import Counter

import numpy as np
import pytest

from openmm_fibre.particles.builders import BUILDERS, chain
from openmm_fibre.particles.primitive import (
    COLUMNS,
    SLOTS,
    PrimitiveFileError,
    format_primitive,
    parse_primitive,
    read_primitive,
    write_primitive,
)
from openmm_fibre.particles.species import Species


def row(sid, xyz, bonds=(), tail=""):
    """One 94-number row: bonds as (partner ID, E, G)."""
    bonds = list(bonds) + [(0, 0, 0)] * (SLOTS - len(bonds))
    fields = [sid, *xyz] + [b[0] for b in bonds] + [b[1] for b in bonds] + [b[2] for b in bonds]
    return " ".join(str(f) for f in fields) + (f"  # {tail}" if tail else "")


def bond_multiset(sp):
    return Counter((int(i), int(j), float(e), float(g)) for (i, j), e, g in zip(sp.bonds, sp.E, sp.G))


def three_subunits():
    return "\n".join([
        "# three touching subunits, bonds listed on one end only",
        "",
        row(7, (0, 0, 0), [(8, 100, 50), (9, 200.5, 0)], tail="first"),
        row(8, (2, 0, 0), [(9, 300, 30)], tail="second"),
        "   # indented comment",
        row(9, (1, 2.5, 0), tail="third: no bonds listed here"),
    ]) + "\n"


# ---------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("name", list(BUILDERS))
def test_round_trip_every_builder(name, tmp_path):
    sp = BUILDERS[name]()
    path = tmp_path / f"{name}.prim"
    write_primitive(sp, path, comment="round trip\nsecond line")
    back = read_primitive(path, radius=sp.radius, mass=sp.mass)
    assert np.array_equal(back.positions, sp.positions)
    assert bond_multiset(back) == bond_multiset(sp)
    np.testing.assert_allclose(np.sort(back.rest_lengths), np.sort(sp.rest_lengths), rtol=1e-14)
    assert len(back.angles) == 0  # bending terms are not part of the format
    assert back.name == name and back.metadata["path"] == str(path)
    # Each bond is on both of its rows: every row lists as many partners as the subunit has bonds.
    rows = [ln.split() for ln in path.read_text().splitlines() if not ln.startswith("#")]
    assert all(len(r) == COLUMNS for r in rows)
    listed = [sum(1 for t in r[4:4 + SLOTS] if t != "0") for r in rows]
    assert listed == list(np.bincount(sp.bonds.ravel(), minlength=sp.n_subunits))


def test_round_trip_with_radius_scaling_and_doubled_bond():
    sp = chain(n=4, radius=1.7)
    doubled = sp.replace(bonds=np.vstack([sp.bonds, [[1, 2]]]), E=np.append(sp.E, 123.25),
                         G=np.append(sp.G, 0.1), rest_lengths=None)
    back = parse_primitive(format_primitive(doubled), radius=1.7)
    assert np.array_equal(back.positions, doubled.positions)
    assert bond_multiset(back) == bond_multiset(doubled)
    assert len(back.bonds) == 4


def test_header_comments():
    sp = BUILDERS["torus"]()
    text = format_primitive(sp, comment="hello")
    head = [ln for ln in text.splitlines() if ln.startswith("#")]
    joined = "\n".join(head)
    assert "torus" in joined and "subunits: 84" in joined and f"bonds: {len(sp.bonds)}" in joined
    assert "bending" in joined and "radius" in joined and "mass" in joined
    assert head[-1] == "# hello"
    bent = format_primitive(chain())
    assert "14 in the species" in bent


def test_write_refuses_more_than_30_bonds():
    n = 32
    ang = np.linspace(0, 2 * np.pi, n - 1, endpoint=False)
    pos = np.vstack([[0, 0, 0], np.column_stack([20 * np.cos(ang), 20 * np.sin(ang), np.zeros(n - 1)])])
    star = Species("star", pos, [(0, k) for k in range(1, n)], 1.0, 1.0)
    with pytest.raises(ValueError, match=r"subunit 0 \(ID 1\).*31 bonds"):
        format_primitive(star)


# ---------------------------------------------------------------------------- hand-written
def test_hand_written_three_subunit_file(tmp_path):
    path = tmp_path / "tri.txt"
    path.write_text(three_subunits())
    sp = read_primitive(path, mass=0.1)
    np.testing.assert_array_equal(sp.positions, [[0, 0, 0], [2, 0, 0], [1, 2.5, 0]])
    assert bond_multiset(sp) == Counter({(0, 1, 100.0, 50.0): 1, (0, 2, 200.5, 0.0): 1,
                                         (1, 2, 300.0, 30.0): 1})
    np.testing.assert_allclose(sp.rest_lengths, [2.0, np.hypot(1, 2.5), np.hypot(1, 2.5)])
    assert sp.mass == 0.1 and sp.name == "tri"
    assert sp.orientation_kind == "axis" and sp.orientation_ref == (0, 2)
    assert sp.aspect_ratio is None
    assert sp.metadata["ids"] == (7, 8, 9)


def test_bond_listed_on_both_ends_counts_once():
    text = "\n".join([row(1, (0, 0, 0), [(2, 5, 5)]), row(2, (3, 0, 0), [(1, 5, 5)])])
    sp = parse_primitive(text)
    assert len(sp.bonds) == 1 and sp.E[0] == 5.0


def test_repeated_partner_is_a_doubled_bond():
    # Thesis 5.2.1: repeat a bond between the same pair to double the local rigidity.
    one_end = "\n".join([row(1, (0, 0, 0), [(2, 5, 1), (2, 5, 1)]), row(2, (2, 0, 0))])
    both_ends = "\n".join([row(1, (0, 0, 0), [(2, 5, 1), (2, 7, 1)]),
                           row(2, (2, 0, 0), [(1, 7, 1), (1, 5, 1)])])
    for text in (one_end, both_ends):
        sp = parse_primitive(text)
        assert len(sp.bonds) == 2
        assert all(tuple(b) == (0, 1) for b in sp.bonds)
    assert sorted(parse_primitive(both_ends).E) == [5.0, 7.0]


def test_overlap_depends_on_radius():
    text = "\n".join([row(1, (0, 0, 0), [(2, 1, 1)]), row(2, (2.5, 0, 0))])
    assert parse_primitive(text, radius=1.0).n_subunits == 2
    with pytest.raises(PrimitiveFileError, match="overlap"):
        parse_primitive(text, radius=1.3)


# ---------------------------------------------------------------------------- malformed files
def many(n_bonds):
    """Subunit 1 at the centre of a ring of n_bonds subunits, each listing the bond to 1."""
    ang = np.linspace(0, 2 * np.pi, n_bonds, endpoint=False)
    lines = [row(1, (0, 0, 0))]
    lines += [row(k + 2, (30 * np.cos(a), 30 * np.sin(a), 0), [(1, 1, 1)]) for k, a in enumerate(ang)]
    return "\n".join(lines)


OK = row(1, (0, 0, 0), [(2, 5, 5)])
BAD_CASES = {
    # name: (text, line of the error, reason keyword)
    "columns": (OK + "\n" + " ".join(row(2, (4, 0, 0)).split()[:-1]), 2, "found 93"),
    "columns_extra": ("# c\n" + row(1, (0, 0, 0)) + " 7", 2, "found 95"),
    "non_numeric": (OK + "\n" + row(2, (4, "zz", 0)), 2, "non-numeric"),
    "non_finite": (OK + "\n" + row(2, (4, "nan", 0)), 2, "non-finite"),
    "non_integer_id": (row(1.5, (0, 0, 0)), 1, "not an integer"),
    "non_positive_id": (row(0, (0, 0, 0)), 1, "non-positive"),
    "negative_id": (row(-3, (0, 0, 0)), 1, "non-positive"),
    "non_integer_partner": (row(1, (0, 0, 0), [(2.5, 1, 1)]) + "\n" + row(2, (4, 0, 0)), 1,
                            "not an integer"),
    "duplicate_id": (OK + "\n" + row(2, (4, 0, 0)) + "\n\n" + row(2, (8, 0, 0)), 4, "duplicate"),
    "missing_id": (OK + "\n" + row(2, (4, 0, 0), [(5, 1, 1)]), 2, "missing ID 5"),
    "self_bond": (row(1, (0, 0, 0), [(1, 1, 1)]), 1, "self-bond"),
    "negative_modulus": (row(1, (0, 0, 0), [(2, -1, 1)]) + "\n" + row(2, (4, 0, 0)), 1, "negative modulus"),
    "negative_shear": (row(1, (0, 0, 0), [(2, 1, -1)]) + "\n" + row(2, (4, 0, 0)), 1, "negative modulus"),
    "empty_slot_modulus": (row(1, (0, 0, 0), [(0, 3, 0)]), 1, "empty"),
    "overlap": (OK + "\n" + row(2, (1.5, 0, 0)) + "\n" + row(3, (1, 1, 1)), 2, "overlapping"),
    "moduli_mismatch": (row(1, (0, 0, 0), [(2, 5, 5)]) + "\n" + row(2, (4, 0, 0), [(1, 6, 5)]), 2,
                        "moduli mismatch"),
    "multiplicity_mismatch": (row(1, (0, 0, 0), [(2, 5, 5), (2, 5, 5)]) + "\n"
                              + row(2, (4, 0, 0), [(1, 5, 5)]), 2, "multiplicity"),
    "too_many_bonds": (many(31), 1, "31 bonds"),
    "empty": ("# nothing here\n\n   \n", 3, "empty file"),
    "really_empty": ("", 1, "empty file"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_malformed_files(case, tmp_path):
    text, line, keyword = BAD_CASES[case]
    path = tmp_path / f"{case}.prim"
    path.write_text(text)
    with pytest.raises(PrimitiveFileError) as exc:
        read_primitive(path)
    err = exc.value
    assert str(err).startswith(f"{path}:{line}: "), str(err)
    assert keyword in err.reason, err.reason
    assert isinstance(err, ValueError) and err.line == line and err.path == str(path)


def test_thirty_bonds_are_allowed():
    sp = parse_primitive(many(30))
    assert np.bincount(sp.bonds.ravel())[0] == 30


def test_error_messages_name_both_lines():
    text = "\n".join([row(1, (0, 0, 0)), "# gap", row(2, (1.0, 0, 0))])
    with pytest.raises(PrimitiveFileError) as exc:
        parse_primitive(text, source="x.prim")
    msg = str(exc.value)
    assert msg.startswith("x.prim:3: ") and "line 1" in msg and "line 3" in msg and "1 apart" in msg
    dup = "\n".join([row(4, (0, 0, 0)), row(4, (5, 0, 0))])
    with pytest.raises(PrimitiveFileError, match=r"x.prim:2: duplicate subunit ID 4 \(first on line 1\)"):
        parse_primitive(dup, source="x.prim")
