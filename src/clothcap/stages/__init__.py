"""Stage runners: each reads its inputs from the capture store, calls the algorithms and
writes its outputs back (measure, acquire, mesh, export, retarget, report, run, scale-out)."""
