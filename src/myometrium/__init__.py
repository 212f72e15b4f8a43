"""myometrium: the pregnant uterus as a lattice of excitable cells under sparse adaptive control.

Implements the model and analyses of Ferro, Somazzi & Sornette, *Pregnancy as a dynamical paradox:
robustness, control and birth onset*.
"""

__version__ = "0.2.0"

from . import _codegen, _jitcache

_codegen.configure()  # before anything is compiled: the SIMD width of the kernels
_jitcache.ensure_fresh()
