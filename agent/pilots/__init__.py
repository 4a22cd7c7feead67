"""Pilots that fly without learning: what every evaluation flies.

=================  ===========================================================================
``policy``         :class:`MLPPolicy`: a trained actor in numpy (no torch), batch-invariant rows;
                   ``load`` reads a checkpoint as flying needs it
``pd_pilot``       :class:`PDPilot`: the classical cascaded-PD baseline on the same coefficients
=================  ===========================================================================
"""
