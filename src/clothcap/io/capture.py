"""Facade: removed by the import sweep; import from clothcap.store.capture instead."""

from clothcap.store.capture import Capture, open_capture

__all__ = ["Capture", "open_capture"]
