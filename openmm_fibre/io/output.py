"""Files of a run read whole: topology.pdb, the observables reader and the checkpoint.

Lengths are written in OpenMM's units with one subunit radius = 1 nm, i.e. 10 Angstrom in PDB
and DCD files; mdtraj and MDAnalysis then report the non-dimensional lengths (mdtraj in nm,
MDAnalysis in Angstrom = 10 x). The per-frame writers are in :mod:`openmm_fibre.io.writers`
(registry), :mod:`openmm_fibre.io.dcd`, :mod:`openmm_fibre.io.h5md` and
:mod:`openmm_fibre.io.checkpoint`.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import h5py
import numpy as np
import openmm.app as app
import openmm.unit as unit

from openmm_fibre.errors import ParameterError, RunError
from openmm_fibre.io.dcd import truncate_dcd
from openmm_fibre.io.h5md import ObservablesWriter, open_h5

__all__ = ["write_topology", "truncate_dcd", "ObservablesWriter", "save_checkpoint", "load_checkpoint",
           "read_observables"]


def write_topology(path, topology, positions):
    """A PDB file of the initial configuration with every bond as CONECT records (one residue per
    particle, one chain). OpenMM's own footer drops every fourth partner of an atom with more
    than four bonds, so the CONECT records are written here.

    Subunits are no chemical element: the element columns stay blank (OpenMM writes "EP", which
    MDAnalysis refuses with a warning per atom); both readers then guess from the name "S"."""
    atoms = list(topology.atoms())
    if len(atoms) > 99999:
        raise ParameterError(f"a PDB file holds at most 99999 atoms; this system has {len(atoms)}")
    with open(path, "w") as f:
        app.PDBFile.writeHeader(topology, f)
        # Raw numbers would be read as Angstrom: state the unit (one subunit radius = 1 nm).
        model = io.StringIO()
        app.PDBFile.writeModel(topology, np.asarray(positions, float) * unit.nanometer, model, keepIds=False)
        for line in model.getvalue().splitlines(keepends=True):
            if line.startswith(("ATOM", "HETATM")):
                line = line[:76] + "  " + line[78:]
            f.write(line)
        partners = [[] for _ in atoms]
        for a, b in topology.bonds():
            partners[a.index].append(b.index)
            partners[b.index].append(a.index)
        for i, js in enumerate(partners):
            for k in range(0, len(js), 4):
                f.write("CONECT%5d" % (i + 1) + "".join("%5d" % (j + 1) for j in js[k:k + 4]) + "\n")
        f.write("END\n")


def read_observables(path) -> dict:
    """The observables of an observables.h5 file as one flat dict: every root dataset
    (``strain``, ``orientation``, ``a2``, ...) as a numpy array and ``attrs``, the run's
    attributes. The H5MD groups (``h5md``, ``particles``) are left out: MDAnalysis reads those."""
    with open_h5(path, "r") as f:
        out = {k: f[k][()] for k in f.keys() if isinstance(f[k], h5py.Dataset)}
        out["attrs"] = dict(f.attrs)
    return out


def save_checkpoint(path, engine_bytes: bytes, meta: dict):
    """Atomic write (temporary file + rename): a kill never leaves half a checkpoint."""
    buf = io.BytesIO()
    np.savez(buf, engine=np.frombuffer(engine_bytes, dtype=np.uint8), meta=json.dumps(meta))
    tmp = Path(str(path) + ".tmp")
    with open(tmp, "wb") as f:
        f.write(buf.getvalue())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(path):
    """(engine bytes, meta dict) of a checkpoint written by :func:`save_checkpoint`; anything
    else is refused with one line naming the file."""
    if not zipfile.is_zipfile(path):
        raise RunError(f"{path}: not a checkpoint written by openmm-fibre (not an .npz archive); "
                       "the file is damaged: start again with --overwrite")
    try:
        with np.load(path, allow_pickle=False) as z:
            return z["engine"].tobytes(), json.loads(str(z["meta"]))
    except (KeyError, ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
        raise RunError(f"{path}: a damaged checkpoint ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'unreadable'}); "
                       "start again with --overwrite") from None
