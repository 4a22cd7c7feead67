"""The command lines: each module parses its arguments and hands over to the other rooms.

=================  ===========================================================================
``train``          ``agent-train``: learn the task over the link
``fly``            ``agent-fly``: fly a pilot without exploration noise, print thesis Table 1
``demo``           ``make fly`` (``python -m agent.cli.demo``): the shipped pilot, 100 episodes
``options``        the vehicle options both share (--udp, --vehicles, --spawn, --ray, ...)
=================  ===========================================================================

This file imports nothing: agent-fly parses ``options`` and starts its vehicles before it
imports numpy and the rest.
"""
