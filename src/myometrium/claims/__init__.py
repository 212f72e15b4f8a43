"""Report rows of the paper's claims, one module per figure group, one function per figure.

Every figure of :mod:`myometrium.experiments` has its claims here, as
``myometrium.claims.<group>.claims_<figure id>(ds) -> list[dict]`` with the figure id exactly as it
is keyed in the experiment's ``FIGURES`` (``claims_2a``, ``claims_A3``, ``claims_5``, ...). Each
reads only the Dataset the figure's ``compute`` returned and gives rows
``{"claim", "measured", "verdict"}`` (:func:`myometrium.claims.common.row`); the report
(:mod:`myometrium.report`) lists them beside the paper's statements.
"""
