"""The browser explorer (``myometrium explore``): a Bokeh server page over :func:`myometrium.engine.simulate`.

:mod:`.session` advances a lattice a frame at a time through the public ``simulate`` API;
:mod:`.server` builds the page and serves it (127.0.0.1 unless asked otherwise). No physics here.
"""
