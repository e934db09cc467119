"""Names, units and descriptions of the FMU-CONTRACT variables (§1-§4): the one table every FMU
slave and the native plant's generator declare their variables from. Pure data, no FMI imports.

Channels are ordered x y z theta psi; ν components u v w q r.
"""
CHANNELS = ("x", "y", "z", "theta", "psi")
ETA = CHANNELS                                                   # plant outputs η
NU = ("u", "v", "w", "q", "r")                                   # plant outputs ν
TAU = ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N")              # generalized forces τ
DIST = tuple(f"dist_{c}" for c in CHANNELS)                      # additive U_d on η̈

ETA_UNITS = ("m", "m", "m", "rad", "rad")                        # η, z1d, e, ρ
NU_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s")               # ν, η̇, z2d
ACC_UNITS = ("m/s2", "m/s2", "m/s2", "rad/s2", "rad/s2")         # η̈, U, U_d, z̈1d
TAU_UNITS = ("N", "N", "N", "N.m", "N.m")

ETA_DESC = ("north position", "east position", "depth (down)", "pitch angle", "heading (continuous)")
NU_DESC = ("surge velocity", "sway velocity", "heave velocity", "pitch rate", "yaw rate")
