"""Experiment ``game`` (Table III, the mixed model). Three ways to get the trials, one analysis:

- :mod:`.in_process`: the whole loop in one process, no ROS (fast sweeps);
- :mod:`.over_graph`: every node its own process, lockstep, recorded to a bag;
- :mod:`.from_bags`: trials recorded earlier (people at the operator station, or a previous run);
- :mod:`.experiment`: ``run(opts)``, Table III, the mixed model, the table lines.
"""
