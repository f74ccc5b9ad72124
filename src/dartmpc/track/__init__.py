"""dartmpc.track — circuits and roads: smooth centre lines, widths, Frenet transforms, loaders.

Public API: :class:`Track`, :func:`load_track`,
:func:`builtin_track_names`, :data:`DEFAULT_TRACK`, :class:`TrackWarning`.
"""

from dartmpc.track.builtin import DEFAULT_TRACK, builtin_track, builtin_track_names
from dartmpc.track.io import load_track, read_tum_csv, read_tuples, read_yaml
from dartmpc.track.track import Track
from dartmpc.track.validate import TrackWarning

__all__ = [
    "DEFAULT_TRACK",
    "Track",
    "TrackWarning",
    "builtin_track",
    "builtin_track_names",
    "load_track",
    "read_tum_csv",
    "read_tuples",
    "read_yaml",
]
