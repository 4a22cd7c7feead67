"""Training: the loop that flies, stores, learns, evaluates and checkpoints, and what it writes.

=================  ===========================================================================
``trainer``        :class:`Trainer`: rollouts in, updates, held-out evaluations, checkpoints,
                   resume (the learner itself is agent/learner/)
``trainlog``       :class:`TrainLog`: the training log as MCAP beside the checkpoints
``curves``         ``episodes.csv`` and the thesis's Figs 8–9 as ``curves.png``
``live``           ``agent-train --foxglove``: training progress live in Foxglove
=================  ===========================================================================
"""
