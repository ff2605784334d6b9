"""Read and write one frame's files in the NOCS layout (CAMERA, REAL and our scenes).

The files and their encodings: docs/data_engine.md#the-nocs-file-layout. Every file is written
atomically; every problem with a file raises :class:`NocsFormatError` naming the file.
"""

from scenegrasp.nocs.io.images import read_depth
from scenegrasp.nocs.io.layout import (
    BGR8_NO_READING,
    DEPTH_ENCODINGS,
    FRAME_SUFFIXES,
    LABEL_FORMAT_VERSION,
    META_FORMATS,
    METRES_SUSPECT_MM,
    NocsFormatError,
    frame_files,
    intrinsics_problem,
)
from scenegrasp.nocs.io.meta import read_meta
from scenegrasp.nocs.io.read import read_frame
from scenegrasp.nocs.io.write import write_frame

__all__ = [
    "BGR8_NO_READING",
    "DEPTH_ENCODINGS",
    "FRAME_SUFFIXES",
    "LABEL_FORMAT_VERSION",
    "META_FORMATS",
    "METRES_SUSPECT_MM",
    "NocsFormatError",
    "frame_files",
    "intrinsics_problem",
    "read_depth",
    "read_frame",
    "read_meta",
    "write_frame",
]
