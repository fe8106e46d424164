"""Retargeting captured cloth to skeletal motion capture (paper section 6.2)."""
