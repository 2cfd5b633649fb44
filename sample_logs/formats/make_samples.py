"""Write the example of each input format in this folder, with the mapping file each needs.

    python sample_logs/formats/make_samples.py

Three seconds of the simulated ``lane_change`` scenario (seed 3) at 1 kHz,
as a testbed would record it:

==========================  =============================  =====================================
file                        mapping                        what it shows
==========================  =============================  =====================================
``canonical.csv``           (none)                         canonical names, SI units
``dspace_export.csv``       ``dspace_export.toml``         ``;``, decimal commas, units row, ms
``can_export.csv``          ``can_export.toml``            ISO 8601 time stamps, units in the map
``testbed.parquet``         ``testbed_parquet.toml``       units in the field metadata
``json.mcap``               ``mcap.toml``                  JSON messages, zstd chunks
``protobuf.mcap``           ``mcap.toml``                  protobuf messages, lz4 chunks
``ros2.mcap``               ``mcap.toml``                  ROS 2 (CDR) messages, zstd chunks
``testbed.mf4``             ``testbed_mf4.toml``           MDF 4.10, units stored in the file
``ros2_sqlite3/``           ``mcap.toml``                  ROS 2 bag directory, sqlite3 storage
``ros2_mcap/``              ``mcap.toml``                  ROS 2 bag directory, MCAP storage
``ros1.bag``                ``mcap.toml``                  ROS 1 bag, lz4 chunks
``daq_export.csv``          ``daq_export.toml``            a DAQ's metadata block, rack force
                                                           merged in at 200 Hz (empty cells)
``can.blf``                 ``can.toml`` (``eps.dbc``)     Vector BLF CAN trace, decoded with the DBC
``can.asc``                 ``can.toml`` (``eps.dbc``)     Vector ASC CAN trace
``can.log``                 ``can.toml`` (``eps.dbc``)     candump log
``can.trc``                 ``can.toml`` (``eps.dbc``)     PEAK TRC trace (version 2.1)
``can_bus.mf4``             ``can.toml`` (``eps.dbc``)     MF4 bus logging (``CAN_DataFrame``)
``daq_waveforms.tdms``      ``daq_waveforms.toml``         NI TDMS waveforms, 1 kHz and 100 Hz
                                                           groups started 5 ms apart, 3 segments,
                                                           its ``.tdms_index`` beside it
``loop_segments.tdms``      ``loop_segments.toml``         NI TDMS logging loop: a time channel,
                                                           30 segments
``mat_v4.mat``              ``mat_flat.toml``              MAT v4 (no header), column vectors
``mat_v5.mat``              ``mat_flat.toml``              MAT v5, compressed, row vectors
``mat_v73.mat``             ``mat_flat.toml``              MAT v7.3 (HDF5), MATLAB's layout
``mat_struct.mat``          ``mat_struct.toml``            MAT v5 nested struct, the rack force
                                                           in a 200 Hz struct with its own time
``mat_v73_struct.mat``      ``mat_struct.toml``            the same struct as MAT v7.3
``mat_simulink.mat``        ``mat_simulink.toml``          Simulink structures with time (a
                                                           muxed signal; the rack at 200 Hz)
``mat_dspace.mat``          ``mat_dspace.toml``            dSPACE ControlDesk recording, two
                                                           rasters, units in the file
==========================  =============================  =====================================

The bags hold the topics and custom message types of ``ros2.mcap``, their
definitions stored in the bag.  In the MCAP files, the bags and the DAQ
export the rack force runs at 200 Hz and in the MF4 file the rack force and
motor speed group at 250 Hz, while the rest is at 1 kHz: the readers align
them onto the wheel-velocity samples.  In the CAN traces the ``RACK``
message (rack force, motor speed) runs at 200 Hz and the multiplexed
``EPS_STAT`` at 250 Hz, its steering angle at 125 Hz.  The TDMS waveforms
are a DAQ's hardware-timed samples (the same scenario simulated without
timestamp jitter); the TDMS logging loop holds the samples of
``testbed.parquet``, its own jittered clock as the ``Time`` channel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from epslog.params import default_params
from epslog.sim import simulate
from epslog.testing.matfiles import write_mat_examples
from epslog.testing.writers import (
    CAN_EXAMPLE_FORMATS,
    EXAMPLE_FORMATS,
    MEASURED,
    quantized_time,
    write_daq_example,
    write_examples,
)

HERE = Path(__file__).resolve().parent


def main() -> None:
    log = simulate("lane_change", default_params(), rng=np.random.default_rng(3), duration=3.0)
    files = write_examples(
        HERE,
        {name: log[name] for name in MEASURED},
        time=quantized_time(log.time),
        rates={"/testbed/rack": 5, "mf4_slow": 4},
        formats=EXAMPLE_FORMATS + CAN_EXAMPLE_FORMATS,
    )
    files["daq_csv"] = write_daq_example(HERE, {name: log[name] for name in MEASURED}, time=quantized_time(log.time))
    files.update(tdms_examples(log))
    files.update(write_mat_samples(log))
    for fmt, (path, mapping) in files.items():
        size = sum(f.stat().st_size for f in path.iterdir()) if path.is_dir() else path.stat().st_size
        print(f"{fmt:14s} {path.name:20s} {size:8d} bytes  {mapping.name if mapping else ''}")


def tdms_examples(log):
    """The TDMS examples: the DAQ's hardware-timed waveforms (no jitter), the logging loop's ``log`` as it is."""
    from dataclasses import replace

    from epslog.sim import SimulationSettings, recording_sensors
    from epslog.testing.tdms import write_tdms_examples
    from epslog.testing.writers import DEFAULT_ORIGIN_NS

    sensors = {channel: replace(sensor, jitter=0.0) for channel, sensor in recording_sensors().items()}
    daq = simulate("lane_change", default_params(), rng=np.random.default_rng(3), duration=3.0,
                   settings=SimulationSettings(rate=1000.0, sensors=sensors))  # fmt: skip
    return write_tdms_examples(HERE, {name: daq[name] for name in MEASURED}, start_ns=DEFAULT_ORIGIN_NS, rate=1000.0,
                               time=quantized_time(log.time), loop_channels={name: log[name] for name in MEASURED})


def write_mat_samples(log) -> dict:
    """The MAT examples (scipy.io for v4 and v5, h5py in MATLAB's layout for v7.3), the rack force at 200 Hz
    in the struct, Simulink and dSPACE layouts."""
    return write_mat_examples(HERE, {name: log[name] for name in MEASURED}, time=quantized_time(log.time),
                              slow_every=5)  # fmt: skip


if __name__ == "__main__":
    main()
