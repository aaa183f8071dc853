"""The browser study station (``perturb-robot serve``): the experimenter's dashboard, each
participant's page and the live table view, on the same session engine as ``session``.

A front end: it sits beside the embodiments, above the experiments, and nothing below imports it.
"""
