"""The thesis task as an MDP (thesis §3.1–3.3.4): what a start, a step's reward, an observation and
an end are, and how a pilot's flights are scored. Nothing here talks to a vehicle.

=================  ===========================================================================
``task``           :class:`TaskConfig` (agent/configs/task.yaml), starts on the sphere, motions,
                   the terminal rules
``rewards``        the reward models (thesis 1–3, progress, min_time)
``observation``    the observation layouts and their scaling
``rowmath``        the formulas' arithmetic on one vehicle (floats) or many (arrays), same bits
``tmin``           T_min, the point-mass time-optimal bound (docs/time-optimal-bound.md)
``optimal_flight`` the shortest open-loop flight of the full dynamics into the success sphere
``evaluate``       evaluation episodes, held-out starts, thesis Table 1, the JSON summary
=================  ===========================================================================
"""
