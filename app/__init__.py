"""The application layer: the commands and services that compose everything below.

Layers, each importing only the ones below it (``tests/test_package.py::test_layers`` holds it):
``throwing`` (task, simulators, objectives, situations) <- ``training`` (datasets, generators)
<- ``search`` (latent and action-space search, suites) <- ``app`` (the ``throwing`` command,
demo, report, bench, the planning service and the studio).
"""
