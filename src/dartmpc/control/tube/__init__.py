"""The robust tube: zonotopes, the disturbance-invariant set, the LQR tube and its schedule,
the tube gain's share that stays damped behind a known delay."""
