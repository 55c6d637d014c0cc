"""What a file is, from its first bytes (never from its name).

| kind | recognised by |
|---|---|
| ``mkv`` | EBML magic ``1A 45 DF A3`` with DocType ``matroska`` (Azure Kinect, k4arecorder) |
| ``ros1`` | ``#ROSBAG V2.0`` (RealSense .bag) |
| ``mcap`` | ``\\x89MCAP0\\r\\n`` (an MCAP file with ROS 2 messages, or one file of a ROS 2 bag) |
| ``db3`` | ``SQLite format 3\\0`` (one file of a ROS 2 sqlite3 bag) |
| ``ros2-zip`` | a zip holding ``metadata.yaml`` and a ``.db3`` / ``.mcap`` (a ROS 2 bag directory, zipped) |
| ``zip`` | any other zip (a demo bundle or a trajectory .npz: ingest's own formats) |
| ``ros2-dir``, ``bundle-dir`` | a directory with ``metadata.yaml`` / ``meta.json`` |
"""
from __future__ import annotations

import io
import zipfile
from pathlib import Path

RECORDING_KINDS = ("mkv", "ros1", "mcap", "db3", "ros2-zip", "ros2-dir")
#: what each kind is called in messages
KIND_NAMES = {"mkv": "Azure Kinect MKV", "ros1": "RealSense bag (ROS 1)", "mcap": "MCAP file",
              "db3": "ROS 2 sqlite3 bag", "ros2-zip": "zipped ROS 2 bag", "ros2-dir": "ROS 2 bag directory",
              "zip": "zip", "bundle-dir": "bundle directory", "unknown": "unknown"}


def detect_bytes(head: bytes, whole: bytes | None = None) -> str:
    """The kind of a file from its first bytes (``whole`` lets a zip be looked into)."""
    if head.startswith(b"\x1a\x45\xdf\xa3"):
        return "mkv" if b"matroska" in head[:64] else "unknown"
    if head.startswith(b"#ROSBAG V2.0"):
        return "ros1"
    if head.startswith(b"\x89MCAP0\r\n"):
        return "mcap"
    if head.startswith(b"SQLite format 3\x00"):
        return "db3"
    if head.startswith(b"PK"):
        if whole is not None:
            try:
                names = zipfile.ZipFile(io.BytesIO(whole)).namelist()
            except (zipfile.BadZipFile, OSError, ValueError, EOFError):
                return "zip"
            if any(n.rsplit("/", 1)[-1] == "metadata.yaml" for n in names) and \
                    any(n.endswith((".db3", ".mcap")) for n in names):
                return "ros2-zip"
        return "zip"
    return "unknown"


def detect_path(path: str | Path) -> str:
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return "ros2-dir"
        if (p / "meta.json").is_file():
            return "bundle-dir"
        return "unknown"
    with open(p, "rb") as f:
        head = f.read(64)
    if head.startswith(b"PK"):
        return detect_bytes(head, p.read_bytes())
    return detect_bytes(head)
