"""Instruments: observers that map the lattice state to what a device records, and writers to the
formats clinicians read. The physics never knows an instrument exists.

* :mod:`.ehg` -- the virtual electrohysterogram: physical scale, electrode layouts, the
  volume-conductor lead field, acquisition (sampling, band-pass filters, noise, quantisation) and
  :class:`~.ehg.EHGObserver`.
* :mod:`.wfdb_io` -- WFDB records out and in (the ``wfdb`` package), validated.
"""
