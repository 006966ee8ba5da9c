"""The pure forward model of the cycloid-pin stage: parameters, profile, relief, clearance (closed forms and
exact geometry), load distribution, backlash and lost motion, manufacturing errors.  No I/O."""
