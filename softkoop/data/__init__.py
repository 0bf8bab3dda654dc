"""Stage 1 of the pipeline: from a robot to trajectories and snapshot pairs.

=====================  ==========================================================================
:mod:`.trajectory`     the data type: ``t (T,)``, ``y (T, n)``, ``u (T, m)``, optional load ``w``
:mod:`.timing`         the sample time: ``Ts`` from time stamps, and the check that model, controller,
                       loop and plant agree on it (:class:`SampleTimeError`)
:mod:`.inputs`         excitation signals: ramp-and-hold (3.66) and sinusoids (4.14)
:mod:`.collect`        run a plant under an input generator and record trajectories
:mod:`.snapshots`      delay embedding (3.18), snapshot pairs, filters, measurement noise
:mod:`.filters`        the moving-average processing of Sec. 3.3.2 (``thesis_filter``)
:mod:`.files`          trajectory files: CSV, SQLite recordings and NPZ (the one reader)
:mod:`.datasets`       the thesis's public data files: local copy, cache or checksummed download
:mod:`.references`     reference trajectories (block M, circles, stars, files)
:mod:`.tracking`       the reference window a controller sees, and the tracking error (4.18)
=====================  ==========================================================================

Samples are rows everywhere: one trajectory is ``(T, n)`` outputs and ``(T, m)`` inputs, several
trajectories are a list, and ``u[k]`` is held from ``t[k]`` to ``t[k+1]``. The submodules are
attributes (``softkoop.data.collect.collect``); only names that are unambiguous across them are
re-exported here.
"""
from . import collect, datasets, files, filters, inputs, references, snapshots, timing, tracking, trajectory
from .collect import run_trial
from .files import TrajectoryFileError, read_trajectories
from .inputs import RampAndHold, Sinusoids
from .references import Reference
from .snapshots import SnapshotPairs, snapshot_pairs
from .timing import SampleTimeError, common_sample_time, loop_rate, sample_time
from .trajectory import Trajectory, as_trajectories

__all__ = ["collect", "datasets", "files", "filters", "inputs", "references", "snapshots", "timing", "tracking",
           "trajectory", "Trajectory", "as_trajectories", "RampAndHold", "Sinusoids", "run_trial", "SnapshotPairs",
           "snapshot_pairs", "Reference", "TrajectoryFileError", "read_trajectories", "SampleTimeError", "sample_time",
           "common_sample_time", "loop_rate"]
