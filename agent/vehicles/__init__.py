"""The vehicles and the link: reaching ``sitl-run`` over MAVLink, one vehicle or many, on this machine
or on Ray workers, and the task flown on them as gymnasium environments.

=================  ===========================================================================
``link``           :class:`Link`: the lean lockstep MAVLink client of one vehicle (UDP)
``links``          :class:`Links`: N vehicles stepped together, found by their HEARTBEATs
``errors``         the link's exceptions (no wire code loaded: spawn raises them early)
``spawn``          :class:`SpawnedVehicles`: ``sitl-run --lockstep`` processes the pilot starts
``stepping``       the one stepping path: N vehicles on the task, as arrays
``env``            :class:`SitlEnv`: one vehicle as a gymnasium environment
``fleet``          :class:`Fleet`: N vehicles at once, failed ones reconnected or dropped
``vector_env``     :class:`VehicleVectorEnv`: a fleet as a ``gymnasium.vector.VectorEnv``
``envs``           the gymnasium registration (``quadsitl/Goto-v0``)
``rollouts``       episodes over a fleet: evaluation by index, training rollouts
``ray_workers``    the same rollouts on Ray workers (the optional ``[ray]`` extra)
=================  ===========================================================================

This file imports nothing: agent-fly --spawn starts its vehicles (``spawn``, ``errors``) before
it loads the wire code.
"""
