"""The root every package of dmpc-cosim may import: the project's error hierarchy (:mod:`dmpc.errors`).

It imports nothing of the project, so it sits below netem, agents, fmus,
training and cosim alike (docs/architecture.md).
"""
