"""Analysis of captures, above the stages: ground-truth scoring (``evaluate``), the capture
report (``report``, ``capture_report``, ``plots``, ``overlay``, ``viewer/``).

The information budget (paper 3.1, appendix B) is ``clothcap.correspond.budget``.
"""
