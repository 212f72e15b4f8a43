"""myometrium: the pregnant uterus as a lattice of excitable cells under sparse adaptive control.

Implements the model and analyses of Ferro, Somazzi & Sornette, *Pregnancy as a dynamical paradox:
robustness, control and birth onset*.
"""

__version__ = "0.2.0"

from . import _jitcache

_jitcache.ensure_fresh()
