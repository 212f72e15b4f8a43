"""myometrium: the pregnant uterus as a lattice of excitable cells under sparse adaptive control.

Implements the model and analyses of Ferro, Somazzi & Sornette, *Pregnancy as a dynamical paradox:
robustness, control and birth onset*.
"""

__version__ = "0.1.0"
