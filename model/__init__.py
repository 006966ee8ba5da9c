"""The pure forward model of the cycloid-pin stage: parameters, profile, relief, clearance (closed forms and
exact geometry), load distribution, backlash and lost motion, manufacturing errors, transmission error and the
two-disc unit (reducer).  No I/O."""
