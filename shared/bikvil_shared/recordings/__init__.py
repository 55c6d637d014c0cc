"""Camera recordings → demo bundles: Azure Kinect MKV, RealSense .bag, ROS 2 bags (sqlite3 / MCAP), MCAP files.

Pure readers (no bus, no HTTP): :func:`import_path` / :func:`import_bytes` write a bundle (docs/bundle.md);
:func:`detect_bytes` / :func:`detect_path` tell the format from the content. Every problem is a
:class:`RecordingError` naming the file, the stream or topic, and what is wrong.
"""
from .common import Calibration, Camera, RecordingError, RecordingLimits
from .detect import RECORDING_KINDS, detect_bytes, detect_path
from .importer import ImportOptions, ImportResult, import_bytes, import_path, parse_objects
from .segment import SegmentSettings

__all__ = ["Calibration", "Camera", "RecordingError", "RecordingLimits", "RECORDING_KINDS", "detect_bytes",
           "detect_path", "ImportOptions", "ImportResult", "import_bytes", "import_path", "parse_objects",
           "SegmentSettings"]
