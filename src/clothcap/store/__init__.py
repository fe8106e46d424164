"""The capture folder: its layout, every path in it, footage reading, locks and the one
fingerprint that ties each stage output to its inputs (docs/formats.md)."""
