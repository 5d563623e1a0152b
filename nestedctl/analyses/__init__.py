"""The analyses a sweep makes of its runs, each one module, in the order of :mod:`.registry`.

An analysis (:class:`.base.Analysis`) says whether it applies to a plan, which extra runs it needs beside
each block of the plan's runs (and how their results join the runs' table), takes each block's data as it
is simulated, and at the end returns its artifacts (:class:`.base.Artifact`: tables, markdown, figures as
:class:`nestedctl.figures.Chart` data, manifest entries) and the results it hands back to the caller.
The study runner (:mod:`nestedctl.experiment`) knows no analysis by name; the writers
(:mod:`nestedctl.outputs`) know only the artifacts' kinds.
"""
