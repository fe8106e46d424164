"""On-disk formats: atomic writes, the capture folder, footage readers."""

from clothcap.io.atomic import atomic_path, write_bytes_atomic, write_text_atomic

__all__ = ["atomic_path", "write_bytes_atomic", "write_text_atomic"]
