"""The PVPDW biped model: its variable table (variables.toml) and its equations (biped.py).

This folder is the one place that changes when the model changes; the FMI layer in
fmu_build/ and the Python package read both files rather than repeating them.
"""
