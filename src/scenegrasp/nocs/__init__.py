"""The NOCS dataset layout: frames in memory, their files, roots of CAMERA, REAL and our scenes."""
