"""The thesis's primitive-matrix particle file (Joung 2003, section 5.2.1, eq. 5.1 and 6.1).

One line per subunit, exactly 94 whitespace-separated numbers::

    ID  x y z  ID_1 .. ID_30  E_1 .. E_30  G_1 .. G_30

``ID`` is a positive integer, (x, y, z) the centre in the particle's local frame, ``ID_k`` the
subunits it is bonded to (0 = empty slot) and ``E_k``, ``G_k`` the non-dimensional extensional
and shear moduli of the bond in slot k. ``#`` starts a comment (whole line or trailing); blank
lines are ignored.

Reading rules
-------------
* IDs map to subunit indices in file order and must be unique.
* A bond may be listed on both of its end rows (counted once; the two listings must agree in
  multiplicity and moduli) or on one row only.
* A partner repeated k times in one row is a k-fold bond: the thesis repeats bonds "between
  the same pair of subunits to locally double the material rigidity" (section 5.2.1). The
  species then holds that pair k times.
* An empty slot (ID 0) must have E = G = 0, so that a shifted column is caught rather than
  silently dropped; a bond (a non-zero ID) must have E > 0, since a bond of zero stiffness holds
  nothing and is refused (leave the pair unbonded).
* The subunits must form one connected body through their bonds (a file with no bonds, or in
  two pieces, is refused, naming the pieces); a file of a single subunit is a sphere.
* A subunit may have at most 30 bonds in all, counting the bonds listed only by its partners
  and each copy of a k-fold bond, since a complete neighbour list must fit its 30 slots.
* Centres closer than one diameter (2*radius) are rejected: subunits of one particle must not
  overlap.

Not part of the format: bending terms, subunit radius and mass, and bond rest lengths (taken
as the distances between the file's centres).
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from openmm_fibre.errors import ParameterError, PrimitiveFileError
from openmm_fibre.particles.species import Species

__all__ = [
    "PrimitiveFileError",
    "read_primitive",
    "parse_primitive",
    "write_primitive",
    "format_primitive",
    "SLOTS",
    "COLUMNS",
]

#: Bond slots per subunit row (eq. 5.1).
SLOTS = 30
#: Numbers per row: ID, x, y, z, 30 IDs, 30 E, 30 G.
COLUMNS = 4 + 3 * SLOTS

_OVERLAP_SLACK = 1e-6
_MODULUS_RTOL = 1e-9


def _as_id(value, what):
    """An integer-valued float as int, else a reason string."""
    if not float(value).is_integer():
        return None, f"{what} {value!r} is not an integer"
    return int(value), None


def parse_primitive(text: str, *, radius: float = 1.0, mass: float = 1.0,
                    name: str | None = None, source: str = "<string>") -> Species:
    """Parse primitive-matrix text (eq. 5.1) into a :class:`Species`.

    Parameters
    ----------
    text : str
        The file contents.
    radius : float
        Subunit radius a, in the length unit of the coordinates (for the overlap check and
        the species).
    mass : float
        Subunit mass m.
    name : str, optional
        Species name; default ``source``.
    source : str
        Label used in error messages and ``metadata["path"]``.

    Returns
    -------
    Species
        Positions as in the file, bonds in order of first listing, rest lengths from the
        coordinates, no bending terms. Orientation "axis" from the first towards the last
        subunit; ``aspect_ratio`` None.

    Raises
    ------
    PrimitiveFileError
        With ``"{source}:{line}: reason"`` for any malformed row (see the module docstring).
    """
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise ParameterError(f"radius={radius!r} is invalid; it must be a finite number > 0")
    err = lambda line, reason: PrimitiveFileError(source, line, reason)  # noqa: E731

    rows = []  # (line number, fields as floats)
    n_lines = 0
    for n_lines, raw in enumerate(text.splitlines(), start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        tokens = body.split()
        if len(tokens) != COLUMNS:
            raise err(n_lines, f"wrong column count: expected {COLUMNS} numbers (ID, x, y, z, "
                               f"{SLOTS} bonded IDs, {SLOTS} E, {SLOTS} G), found {len(tokens)}")
        values = []
        for col, tok in enumerate(tokens, start=1):
            try:
                v = float(tok)
            except ValueError:
                raise err(n_lines, f"non-numeric field {tok!r} in column {col}") from None
            if not math.isfinite(v):
                raise err(n_lines, f"non-finite number {tok!r} in column {col}")
            values.append(v)
        rows.append((n_lines, values))
    if not rows:
        raise err(max(n_lines, 1), "empty file: no subunit rows (only blank or comment lines)")

    index_of, line_of = {}, []
    ids, positions = [], []
    for line, v in rows:
        sid, why = _as_id(v[0], "subunit ID")
        if why:
            raise err(line, why)
        if sid <= 0:
            raise err(line, f"non-positive subunit ID {sid} (IDs are positive integers)")
        if sid in index_of:
            raise err(line, f"duplicate subunit ID {sid} (first on line {line_of[index_of[sid]]})")
        index_of[sid] = len(ids)
        line_of.append(line)
        ids.append(sid)
        positions.append(v[1:4])

    # listed[(i, j)][i] = moduli (E, G) of each copy of bond i-j as listed in row i.
    listed = defaultdict(lambda: defaultdict(list))
    order = []
    for i, (line, v) in enumerate(rows):
        partners = v[4:4 + SLOTS]
        Es = v[4 + SLOTS:4 + 2 * SLOTS]
        Gs = v[4 + 2 * SLOTS:]
        for k, (p, e, g) in enumerate(zip(partners, Es, Gs), start=1):
            pid, why = _as_id(p, f"bonded ID in slot {k}")
            if why:
                raise err(line, why)
            if pid < 0:
                raise err(line, f"negative bonded ID {pid} in slot {k} (0 marks an empty slot)")
            if e < 0 or g < 0:
                raise err(line, f"negative modulus in slot {k}: E={e!r}, G={g!r} (moduli must be >= 0)")
            if pid == 0:
                if e != 0 or g != 0:
                    raise err(line, f"slot {k} is empty (ID 0) but has E={e!r}, G={g!r}; "
                                    f"empty slots must have E = G = 0")
                continue
            if pid == ids[i]:
                raise err(line, f"self-bond: subunit {pid} lists itself in slot {k}")
            if e == 0:
                raise err(line, f"bond to {pid} in slot {k} has E = 0: every bond needs E > 0 (a bond of zero "
                                f"stiffness holds nothing; leave the slot empty: ID 0)")
            if pid not in index_of:
                raise err(line, f"bond to missing ID {pid} in slot {k} (no row has that ID)")
            j = index_of[pid]
            key = (min(i, j), max(i, j))
            if key not in listed:
                order.append(key)
            listed[key][i].append((e, g))

    bonds, E, G = [], [], []
    count = np.zeros(len(ids), int)
    for key in order:
        i, j = key
        by_row = listed[key]
        a, b = by_row.get(i, []), by_row.get(j, [])
        if a and b:
            if len(a) != len(b):
                raise err(line_of[j], f"bond multiplicity mismatch: subunit {ids[i]} (line "
                                      f"{line_of[i]}) lists {ids[j]} {len(a)} time(s) but subunit "
                                      f"{ids[j]} (line {line_of[j]}) lists {ids[i]} {len(b)} time(s)")
            for (ea, ga), (eb, gb) in zip(sorted(a), sorted(b)):
                if not (math.isclose(ea, eb, rel_tol=_MODULUS_RTOL)
                        and math.isclose(ga, gb, rel_tol=_MODULUS_RTOL)):
                    raise err(line_of[j], f"moduli mismatch for bond {ids[i]}-{ids[j]}: line "
                                          f"{line_of[i]} gives E={ea!r}, G={ga!r} but line "
                                          f"{line_of[j]} gives E={eb!r}, G={gb!r}")
        for e, g in (a or b):
            bonds.append(key)
            E.append(e)
            G.append(g)
        count[i] += len(a or b)
        count[j] += len(a or b)
    for i in np.nonzero(count > SLOTS)[0]:
        raise err(line_of[i], f"subunit {ids[i]} has {count[i]} bonds, more than the {SLOTS} "
                              f"bond slots of a row (counting bonds listed only by its partners "
                              f"and each copy of a repeated bond)")

    pos = np.array(positions, float)
    limit = 2.0 * radius * (1.0 - _OVERLAP_SLACK)
    pairs = cKDTree(pos).query_pairs(limit, output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
        close = pairs[d < limit]
        if len(close):
            close = np.sort(close, axis=1)
            i, j = close[np.lexsort((close[:, 1], close[:, 0]))[0]]
            dist = float(np.linalg.norm(pos[i] - pos[j]))
            raise err(line_of[j], f"overlapping subunits: {ids[i]} (line {line_of[i]}) and "
                                  f"{ids[j]} (line {line_of[j]}) are {dist:.6g} apart, closer "
                                  f"than one diameter 2*radius = {2 * radius:g}")

    _check_connected(pos, bonds, ids, line_of, err)
    return Species(
        name=Path(source).stem if name is None else name,
        positions=pos,
        bonds=np.array(bonds, np.int64).reshape(-1, 2),
        E=np.array(E, float),
        G=np.array(G, float),
        radius=float(radius),
        mass=float(mass),
        orientation_kind="axis",
        orientation_ref=(0, len(ids) - 1),
        aspect_ratio=None,
        metadata={"path": str(source), "ids": tuple(ids)},
    )


def _check_connected(pos, bonds, ids, line_of, err):
    """Refuse a file whose subunits are not one body joined by bonds (it would be reported as one
    particle, with an orientation and orbit constant that mean nothing)."""
    n = len(pos)
    if n == 1:
        return
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    b = np.array(bonds, np.int64).reshape(-1, 2)
    g = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    count, label = connected_components(g, directed=False)
    if count > 1:
        first = [int(np.flatnonzero(label == c)[0]) for c in range(min(count, 3))]
        where = ", ".join(f"subunit {ids[i]} (line {line_of[i]})" for i in first)
        more = "" if count <= 3 else ", ..."
        raise err(line_of[first[1]], f"the {n} subunits form {count} separate pieces "
                                     f"({'no bonds at all' if len(b) == 0 else f'{len(b)} bonds'}; pieces starting at "
                                     f"{where}{more}), not one connected body: a particle file holds one particle")


def read_primitive(path, *, radius: float = 1.0, mass: float = 1.0,
                   name: str | None = None) -> Species:
    """Read a primitive-matrix file (eq. 5.1); see :func:`parse_primitive`.

    ``name`` defaults to the file's stem; ``metadata["path"]`` records the path.
    """
    path = Path(path)
    return parse_primitive(path.read_text(), radius=radius, mass=mass,
                           name=path.stem if name is None else name, source=str(path))


def _num(v) -> str:
    # Shortest repr that reads back to the same double.
    v = float(v)
    return "0" if v == 0 else repr(v)


def format_primitive(species: Species, *, comment: str | None = None) -> str:
    """The primitive-matrix text (eq. 5.1) of ``species``.

    Each bond is listed on both of its end rows (complete neighbour lists), a k-fold bond k
    times; IDs are 1-based subunit indices and numbers are written repr-exact, so reading the
    text back gives the same positions, bonds and moduli.

    Parameters
    ----------
    species : Species
        The particle to write.
    comment : str, optional
        Extra text for the header (each line becomes a ``#`` comment).

    Raises
    ------
    ValueError
        If a subunit has more than 30 bonds (the row has 30 slots).
    """
    n = species.n_subunits
    slots = [[] for _ in range(n)]
    for (i, j), e, g in zip(species.bonds, species.E, species.G):
        slots[i].append((j, e, g))
        slots[j].append((i, e, g))
    for i, s in enumerate(slots):
        if len(s) > SLOTS:
            raise ParameterError(f"subunit {i} (ID {i + 1}) of {species.name!r} has {len(s)} bonds; "
                             f"a primitive-matrix row holds at most {SLOTS}")
    head = [
        "# primitive matrix (Joung 2003, eq. 5.1): ID x y z, 30 bonded IDs, 30 E, 30 G",
        f"# species: {species.name}",
        f"# subunits: {n}",
        f"# bonds: {len(species.bonds)}",
        "# not stored: bending terms"
        + (f" ({len(species.angles)} in the species)" if len(species.angles) else "")
        + ", subunit radius and mass; rest lengths are the distances between these centres",
    ]
    if comment:
        head += [f"# {line}".rstrip() for line in str(comment).splitlines()]
    out = head
    for i in range(n):
        s = slots[i] + [(-1, 0.0, 0.0)] * (SLOTS - len(slots[i]))
        fields = [str(i + 1)] + [_num(c) for c in species.positions[i]]
        fields += [str(j + 1) for j, _, _ in s]
        fields += [_num(e) for _, e, _ in s]
        fields += [_num(g) for _, _, g in s]
        out.append(" ".join(fields))
    return "\n".join(out) + "\n"


def write_primitive(species: Species, path, *, comment: str | None = None) -> None:
    """Write ``species`` as a primitive-matrix file; see :func:`format_primitive`."""
    Path(path).write_text(format_primitive(species, comment=comment))
