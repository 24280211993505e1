"""OpenFOAM side of the external path: dictionary and field IO, mesh and case writer, runner.

Everything here is plain Python (no PyFoam): :mod:`coupler.foam.dictionary` parses and writes
OpenFOAM's ``FoamFile`` format, :mod:`coupler.foam.fields` reads and writes fields in ASCII and
binary, :mod:`coupler.foam.mesh` turns the case's box grid into a ``blockMeshDict``,
:mod:`coupler.foam.case_writer` writes a whole OpenFOAM case from a :class:`coupler.case.Case`,
:mod:`coupler.foam.runner` runs OpenFOAM programs (serial or MPI), :mod:`coupler.foam.run`
builds a case's mesh and lists its time folders, :mod:`coupler.foam.exchange` is the Python end
of the plugin's per-step exchange and :mod:`coupler.foam.participant` is OpenFOAM as a fluid
participant of the simulation loop (:class:`~coupler.foam.participant.FoamParticipant`).
"""

from coupler.foam.dictionary import Dimensions, FoamFile, Nonuniform, Quoted, Uniform, parse_foam, read_foam_file
from coupler.foam.fields import FoamField, read_field, write_field
from coupler.foam.mesh import BoxGrid, block_mesh_dict

__all__ = [
    "BoxGrid",
    "Dimensions",
    "FoamField",
    "FoamFile",
    "Nonuniform",
    "Quoted",
    "Uniform",
    "block_mesh_dict",
    "parse_foam",
    "read_field",
    "read_foam_file",
    "write_field",
]
