"""Force laws of chutedyn: atmosphere, coefficient tables, apparent mass, inflation, riser, mortar.

Everything here works in SI units and knows nothing of MuJoCo's model layout beyond what a
caller hands it, except `aero.apparent_mass.AddedMassInjector` and `aero.riser.TendonForce`,
which write into an `mjData` they are given. Nothing in `aero` imports `models` or `runner`.
"""
