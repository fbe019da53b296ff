# Lossless, no delay, unlimited capacity: the paper's networked simulations.
# Every sample still goes through the emulation layer (pass-through).
name: ideal
