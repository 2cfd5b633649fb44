"""Writing MATLAB MAT files as MATLAB, Simulink and dSPACE ControlDesk save them.

* :func:`write_mat_v5`: versions 4 and 5 through :func:`scipy.io.savemat`
  (structs from dicts, struct arrays from lists of dicts), and objects
  (:class:`MatObject`) as the opaque elements MATLAB writes for its classdef
  objects, which scipy does not write;
* :func:`write_mat_v73`: version 7.3 with h5py in MATLAB's own layout: the
  512-byte user block with MATLAB's text header, ``MATLAB_class`` on every
  variable, arrays transposed, char arrays as ``uint16``, structs as groups
  with ``MATLAB_fields``, struct arrays and cells as object references into
  ``#refs#``, objects as ``uint32`` datasets with ``MATLAB_object_decode``;
* :func:`simulink_structure` and :func:`dspace_recording`: the layouts of a
  Simulink "Structure With Time" and of a ControlDesk recording;
* :func:`write_mat_examples`: one recording in each layout, with the map each needs.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import atomic_path

#: What a MAT header says before its creation time.
_PLATFORM = "GLNXA64"
#: The date every example states it was created on (the files are the same on every run).
_CREATED = "Thu Jan  1 00:00:00 2026"


@dataclass(frozen=True)
class MatObject:
    """A MATLAB object of class ``mclass`` (``"timeseries"``), written as MATLAB writes one: undecodable."""

    mclass: str


def _struct_array(records: Sequence[Mapping]) -> np.ndarray:
    """A ``1xN`` struct array for :func:`scipy.io.savemat`: a structured array of object fields."""
    names = list(records[0])
    arr = np.empty((1, len(records)), dtype=[(n, object) for n in names])
    for k, rec in enumerate(records):
        for n in names:
            arr[0, k][n] = _for_scipy(rec[n])
    return arr


def _for_scipy(value):
    if isinstance(value, Mapping):
        return {k: _for_scipy(v) for k, v in value.items()}
    if isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
        return _struct_array(value)
    return value


def write_mat_v5(path: str | Path, variables: Mapping[str, object], *, version: str = "5", compress: bool = True,
                 oned_as: str = "row", created: str = _CREATED) -> Path:  # fmt: skip
    """Write ``variables`` as a MAT file of ``version`` ``"5"`` or ``"4"`` (scipy.io.savemat).

    Values: numpy arrays, strings, dicts (structs), lists of dicts with the
    same keys (``1xN`` struct arrays), :class:`MatObject` (v5 only: an
    opaque element with MATLAB's ``MCOS`` type system, as ``save`` writes a
    ``timeseries``).  ``oned_as``: 1-D arrays as ``"row"`` or ``"column"``
    vectors.  A v5 file gets the text header MATLAB writes, stating
    ``created`` (the same file on every run).
    """
    from scipy.io import savemat

    path = Path(path)
    objects = {k: v for k, v in variables.items() if isinstance(v, MatObject)}
    plain = {k: _for_scipy(v) for k, v in variables.items() if k not in objects}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            savemat(fh, plain, format=version, do_compression=compress and version == "5", oned_as=oned_as)
        if version == "5":
            with open(tmp, "r+b") as fh:
                text = f"MATLAB 5.0 MAT-file, Platform: {_PLATFORM}, Created on: {created}".encode("ascii")
                fh.write(text.ljust(116, b" ")[:116])
        if objects:
            with open(tmp, "ab") as fh:
                for name, obj in objects.items():
                    fh.write(_opaque_element(name, obj.mclass))
    return path


def _tagged(mtype: int, data: bytes) -> bytes:
    """A v5 data element: its tag (type, byte count) and its data, padded to 8 bytes."""
    return struct.pack("<II", mtype, len(data)) + data + bytes(-len(data) % 8)


def _opaque_element(name: str, mclass: str) -> bytes:
    """The miMATRIX element MATLAB writes for a classdef object: array flags of class mxOPAQUE, its name,
    the type system ``MCOS``, the class name, and the object's reference into the subsystem as uint32s."""
    mi_int8, mi_int32, mi_uint32, mi_matrix = 1, 5, 6, 14
    mx_opaque, mx_uint32 = 17, 13
    ref = np.array([0xDD000000, 2, 1, 1, 1, 1], dtype="<u4")
    metadata = (_tagged(mi_uint32, struct.pack("<II", mx_uint32, 0)) + _tagged(mi_int32, struct.pack("<ii", 6, 1))
                + _tagged(mi_int8, b"") + _tagged(mi_uint32, ref.tobytes()))  # fmt: skip
    body = (_tagged(mi_uint32, struct.pack("<II", mx_opaque, 0)) + _tagged(mi_int8, name.encode("ascii"))
            + _tagged(mi_int8, b"MCOS") + _tagged(mi_int8, mclass.encode("ascii"))
            + _tagged(mi_matrix, metadata))  # fmt: skip
    return _tagged(mi_matrix, body)


# --- version 7.3 ------------------------------------------------------------------------------


def mat73_header(*, platform: str = _PLATFORM, created: str = _CREATED) -> bytes:
    """The 512-byte user block MATLAB writes before the HDF5 data: text header, version 0x0200, ``IM``."""
    text = f"MATLAB 7.3 MAT-file, Platform: {platform}, Created on: {created} HDF5 schema 1.00 .".encode("ascii")
    return text.ljust(116, b" ")[:116] + bytes(8) + b"\x00\x02IM" + bytes(512 - 128)


def write_mat_v73(path: str | Path, variables: Mapping[str, object], *, oned_as: str = "row",
                  header: bytes | None = None) -> Path:  # fmt: skip
    """Write ``variables`` as a MAT 7.3 file in MATLAB's layout (see the module docstring).

    Values as for :func:`write_mat_v5` (also lists of other values: ``1xN``
    cells).  ``header``: the 512 bytes before the HDF5 data (MATLAB's by
    default, :func:`mat73_header`).
    """
    import h5py

    path = Path(path)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", userblock_size=512, libver="earliest") as f:
            writer = _Hdf5Writer(f, oned_as)
            for name, value in variables.items():
                writer.write(f, name, value)
        with open(tmp, "r+b") as fh:
            fh.write(mat73_header() if header is None else header)
    return path


class _Hdf5Writer:
    """Writes values into an HDF5 file as MATLAB does (one object per value, items of cells and struct arrays
    in ``#refs#``)."""

    _CLASSES = {"f8": "double", "f4": "single", "b1": "logical", "i1": "int8", "u1": "uint8", "i2": "int16",
                "u2": "uint16", "i4": "int32", "u4": "uint32", "i8": "int64", "u8": "uint64"}  # fmt: skip

    def __init__(self, f, oned_as: str):
        import h5py

        self.f, self.h5py, self.oned_as, self.count = f, h5py, oned_as, 0

    def _refs(self):
        if "#refs#" not in self.f:
            refs = self.f.create_group("#refs#")
            empty = refs.create_dataset("a", data=np.zeros(2, dtype=np.uint64))
            _class(empty, "canonical empty")
            empty.attrs.create("MATLAB_empty", np.uint8(1))
        return self.f["#refs#"]

    def _item(self, value):
        """Write ``value`` into ``#refs#`` and return its object reference."""
        self.count += 1
        name = _ref_name(self.count)
        self.write(self._refs(), name, value)
        return self._refs()[name].ref

    def write(self, parent, name: str, value) -> None:
        if isinstance(value, MatObject):
            ds = parent.create_dataset(name, data=np.array([[0xDD000000, 2, 1, 1, 1, 1]], dtype=np.uint32).T)
            _class(ds, value.mclass)
            ds.attrs.create("MATLAB_object_decode", np.int32(3))
        elif isinstance(value, str):
            codes = np.frombuffer(value.encode("utf-16-le"), dtype="<u2").reshape(-1, 1)
            ds = parent.create_dataset(name, data=codes if codes.size else np.zeros(2, dtype=np.uint64))
            _class(ds, "char")
            ds.attrs.create("MATLAB_int_decode", np.int32(2))
            if not codes.size:
                ds.attrs.create("MATLAB_empty", np.uint8(1))
        elif isinstance(value, Mapping):
            group = parent.create_group(name)
            for key, item in value.items():
                self.write(group, key, item)
            self._struct_attrs(group, list(value))
        elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
            group = parent.create_group(name)
            for key in value[0]:
                refs = np.array([[self._item(rec[key])] for rec in value], dtype=self.h5py.ref_dtype)
                group.create_dataset(key, data=refs)  # (N, 1) in HDF5: MATLAB's 1xN
            self._struct_attrs(group, list(value[0]))
        elif isinstance(value, list):
            refs = np.array([[self._item(v)] for v in value], dtype=self.h5py.ref_dtype)
            _class(parent.create_dataset(name, data=refs), "cell")
        else:
            self._array(parent, name, np.asarray(value))

    def _array(self, parent, name: str, arr: np.ndarray) -> None:
        if arr.ndim < 2:
            arr = arr.reshape((1, -1) if self.oned_as == "row" else (-1, 1)) if arr.ndim else arr.reshape(1, 1)
        mclass = self._CLASSES[f"{arr.dtype.kind}{arr.dtype.itemsize}"]
        data = arr.T.astype(np.uint8) if mclass == "logical" else arr.T  # HDF5 keeps C order: MATLAB's transposed
        big = data.size >= 1024
        ds = parent.create_dataset(name, data=np.ascontiguousarray(data), compression="gzip" if big else None,
                                   compression_opts=3 if big else None)  # fmt: skip
        _class(ds, mclass)
        if mclass == "logical":
            ds.attrs.create("MATLAB_int_decode", np.int32(1))

    def _struct_attrs(self, group, fields: list[str]) -> None:
        _class(group, "struct")
        vlen = self.h5py.vlen_dtype(np.dtype("S1"))
        names = np.empty(len(fields), dtype=object)
        for k, f in enumerate(fields):
            names[k] = np.array(list(f.encode("ascii")), dtype=np.uint8).view("S1")
        group.attrs.create("MATLAB_fields", names, dtype=vlen)


def _class(obj, mclass: str) -> None:
    obj.attrs.create("MATLAB_class", np.bytes_(mclass))


def _ref_name(k: int) -> str:
    """MATLAB's names of the items in ``#refs#``: ``b``, ``c``, ... ``z``, ``ba``, ... (``a`` is the canonical empty)."""
    letters = "abcdefghijklmnopqrstuvwxyz"
    out = ""
    while True:
        out = letters[k % 26] + out
        k //= 26
        if k == 0:
            return out


# --- the layouts of Simulink and dSPACE -------------------------------------------------------


def simulink_structure(time: np.ndarray, signals: Sequence[tuple[str, np.ndarray]], *, block: str) -> dict:
    """A Simulink "Structure With Time" as a To Workspace block saves it.

    ``signals``: ``(label, values)``, values of shape (n,) or (n, k) (a muxed
    signal of k columns); ``label`` may be empty.  ``time`` and each values
    array are columns, one row per time step.
    """
    elements = []
    for label, values in signals:
        values = np.asarray(values, dtype=np.float64)
        values = values.reshape(-1, 1) if values.ndim == 1 else values
        elements.append({"values": values, "dimensions": np.float64(values.shape[1]), "label": label,
                         "blockName": block})  # fmt: skip
    return {"time": np.asarray(time, dtype=np.float64).reshape(-1, 1), "signals": elements, "blockName": block}


def dspace_recording(rasters: Sequence[tuple[str, np.ndarray]],
                     signals: Sequence[tuple[str, np.ndarray, str, int]]) -> dict:  # fmt: skip
    """A dSPACE ControlDesk recording: ``X`` (rasters: ``(raster name, times)``), ``Y`` (signals:
    ``(full name, values, unit, 1-based raster index)``), with ``Description`` as ControlDesk writes one."""
    xs = [{"Name": "Time", "Type": "Time", "Data": np.asarray(t, dtype=np.float64).reshape(1, -1), "Unit": "s",
           "Raster": raster} for raster, t in rasters]  # fmt: skip
    ys = [{"Name": name, "Type": "Value", "Data": np.asarray(v, dtype=np.float64).reshape(1, -1), "Unit": unit,
           "Raster": rasters[x - 1][0], "XIndex": np.float64(x)} for name, v, unit, x in signals]  # fmt: skip
    description = {"General": {"DateTime": "2026-01-01 00:00:00", "Creator": "ControlDesk"}}
    return {"Description": description, "X": xs, "Y": ys}


# --- one recording in every layout --------------------------------------------------------------

#: The examples of :func:`write_mat_examples`: key to (file name, map name).
MAT_EXAMPLES = {
    "mat_v4": ("mat_v4.mat", "mat_flat.toml"),
    "mat_v5": ("mat_v5.mat", "mat_flat.toml"),
    "mat_v73": ("mat_v73.mat", "mat_flat.toml"),
    "mat_struct": ("mat_struct.mat", "mat_struct.toml"),
    "mat_v73_struct": ("mat_v73_struct.mat", "mat_struct.toml"),
    "mat_simulink": ("mat_simulink.mat", "mat_simulink.toml"),
    "mat_dspace": ("mat_dspace.mat", "mat_dspace.toml"),
}
#: Where the dSPACE example's signals sit in the model: the paths of their full ``Name``.
DSPACE_PATHS = {"SWA_Speed": "Model Root/EPS/Sensors", "TBT_Nm": "Model Root/EPS/Sensors",
                "SWA": "Model Root/EPS/Sensors", "MotTrq": "Model Root/EPS/Motor", "MotSpd": "Model Root/EPS/Motor",
                "RackForce": "Model Root/Testbed/Rack"}  # fmt: skip


def write_mat_examples(folder: str | Path, channels: Mapping[str, np.ndarray], *, time: np.ndarray,
                       slow_every: int = 5, keys: Sequence[str] | None = None) -> dict[str, tuple[Path, Path]]:  # fmt: skip
    """Write one recording in each MAT layout of :data:`MAT_EXAMPLES`, with the map each needs.

    Parameters
    ----------
    folder : str or Path
        Where to write (it must exist).
    channels : mapping of str to ndarray, shape (n,)
        The measured canonical channels (:data:`epslog.testing.writers.MEASURED`),
        SI units; the files hold them in the testbed's names and units
        (:data:`epslog.testing.writers.TESTBED_NAMES`: ``SWA_Speed`` in deg/s, ...),
        as the other examples do.
    time : ndarray, shape (n,)
        Sample times [s].
    slow_every : int
        The rack force of the struct, Simulink and dSPACE examples is kept at
        every ``slow_every``-th sample (a slower struct, structure with time,
        raster); the flat files hold every channel at the full rate.
    keys : sequence of str, optional
        A subset of :data:`MAT_EXAMPLES` (all by default).

    Returns
    -------
    dict of str to (Path, Path)
        Example key to (MAT file, map file).
    """
    from ..units import from_si
    from .writers import TESTBED_NAMES

    folder = Path(folder)
    keys = list(MAT_EXAMPLES if keys is None else keys)
    time = np.asarray(time, dtype=np.float64)
    flat = {name: np.asarray(from_si(channels[c], unit), dtype=np.float64) for c, (name, unit) in TESTBED_NAMES.items()}
    units = {name: unit for name, unit in TESTBED_NAMES.values()}
    k = slow_every
    rig = {"time": time, "column": {n: flat[n] for n in ("SWA_Speed", "TBT_Nm", "SWA")},
           "motor": {n: flat[n] for n in ("MotTrq", "MotSpd")},
           "rack": {"time": time[::k], "RackForce": flat["RackForce"][::k]},
           "info": {"rig": "EPS-HIL rack 3", "sample_rate": np.float64(1000.0)}}  # fmt: skip
    writers = {
        "mat_v4": lambda p: write_mat_v5(p, {"t": time, **flat}, version="4", oned_as="column"),
        "mat_v5": lambda p: write_mat_v5(p, {"time": time, **flat}),
        "mat_v73": lambda p: write_mat_v73(p, {"Time": time, **flat}, oned_as="column"),
        "mat_struct": lambda p: write_mat_v5(p, {"rig": rig}),
        "mat_v73_struct": lambda p: write_mat_v73(p, {"rig": rig}),
        "mat_simulink": lambda p: write_mat_v5(p, _simulink_example(time, flat, k), compress=False),  # save -v6
        "mat_dspace": lambda p: write_mat_v5(p, {"eps_rec": _dspace_example(time, flat, units, k)}),
    }
    maps = _mat_maps(units)
    out = {}
    for key in keys:
        file, mapping = MAT_EXAMPLES[key]
        path = writers[key](folder / file)
        map_path = folder / mapping
        with atomic_path(map_path) as tmp:
            tmp.write_text(maps[mapping], encoding="utf-8")
        out[key] = (path, map_path)
    return out


def _simulink_example(time: np.ndarray, flat: dict, k: int) -> dict:
    """A To Workspace structure of the column and motor signals (two muxed), and a scope's of the rack force."""
    eps_log = simulink_structure(time, [("steering", np.column_stack([flat["SWA_Speed"], flat["SWA"]])),
                                        ("TBT_Nm", flat["TBT_Nm"]),
                                        ("motor", np.column_stack([flat["MotTrq"], flat["MotSpd"]]))],
                                 block="eps_rig/To Workspace")  # fmt: skip
    rack_log = simulink_structure(time[::k], [("RackForce", flat["RackForce"][::k])], block="eps_rig/Rack Scope")
    return {"eps_log": eps_log, "rack_log": rack_log}


def _dspace_example(time: np.ndarray, flat: dict, units: Mapping[str, str], k: int) -> dict:
    """A ControlDesk recording: the rack force on a raster of every ``k``-th sample, the rest at the full rate."""
    rasters = [("Periodic Task 1", time), (f"Periodic Task {k}", time[::k])]
    signals = [(f"{DSPACE_PATHS[n]}/{n}", flat[n][::k] if n == "RackForce" else flat[n], units[n],
                2 if n == "RackForce" else 1) for n in DSPACE_PATHS]  # fmt: skip
    return dspace_recording(rasters, signals)


def _mat_maps(units: Mapping[str, str]) -> dict[str, str]:
    """The maps of the examples: names by each layout's rules, units where the file holds none."""
    from .writers import TESTBED_NAMES

    def entry(channel: str, source: str, unit: bool = True) -> str:
        name = TESTBED_NAMES[channel][0]
        return f'{channel} = {{ source = "{source}", unit = "{units[name]}" }}' if unit else f'{channel} = "{source}"'

    flat = [entry(c, TESTBED_NAMES[c][0]) for c in TESTBED_NAMES]
    where = {"SWA_Speed": "column", "TBT_Nm": "column", "SWA": "column", "MotTrq": "motor", "MotSpd": "motor",
             "RackForce": "rack"}  # fmt: skip
    nested = [entry(c, f"rig.{where[n]}.{n}") for c, (n, _) in TESTBED_NAMES.items()]
    simulink = [entry("wheel_velocity", "eps_log.steering(1)"), entry("torsion_bar_torque", "TBT_Nm"),
                entry("motor_torque", "eps_log.motor(1)"), entry("rack_force", "RackForce"),
                entry("motor_velocity", "eps_log.signals(3).values(:,2)"), entry("steering_angle", "steering(2)")]  # fmt: skip
    dspace = [entry("wheel_velocity", "Model Root/EPS/Sensors/SWA_Speed", False),
              entry("torsion_bar_torque", "TBT_Nm", False), entry("motor_torque", "Model Root/EPS/Motor/MotTrq", False),
              entry("rack_force", "RackForce", False), entry("motor_velocity", "MotSpd", False),
              entry("steering_angle", "SWA", False)]  # fmt: skip

    def text(comment: str, lines: list[str]) -> str:
        return f"# {comment}\n[channels]\n" + "\n".join(lines) + "\n"

    return {
        "mat_flat.toml": text("MAT files of flat variables (v4, v5, v7.3): variable names; the time is found as "
                              "t, time or Time; MAT files hold no units, so they are given here", flat),
        "mat_struct.toml": text("MAT struct (v5, v7.3): VAR.FIELD paths; each struct's time vector times its "
                                "fields (rig.rack.time the rack force's, rig.time the rest)", nested),
        "mat_simulink.toml": text("Simulink structures with time: VAR.LABEL, LABEL alone where unique, "
                                  "VAR.LABEL(j) for a column of a muxed signal, VAR.signals(i).values(:,j)",
                                  simulink),
        "mat_dspace.toml": text("dSPACE ControlDesk recording: the full Name, or its last component where "
                                "unique; units from the file's Unit fields", dspace),
    }
