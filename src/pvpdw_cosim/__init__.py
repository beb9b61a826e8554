"""pvpdw-cosim: the PVPDW biped of Asano & Luo as CasADi model, FMI 2.0 FMU and gait analysis."""
__version__ = "0.1.0"
