# Model B0 of Zeng, Liette, Noll & Singh (SAE Int. J. Alt. Power. 4(2), 2015), 3-point mounting,
# with a measured-style dynamic stiffness on every bushing's translations: storage stiffness and loss
# factor against frequency as a mount test rig reports them (a filled natural rubber's shape: the
# storage rises 26 % from 5 Hz to 2 kHz while the loss factor rises from 0.04 to 0.085, as
# Kramers–Kronig ties them), 8.45 kN/mm and η 0.07 at the 650 Hz mount resonance. The table is
# representative, not a measurement of a particular part. The rotations hold η 0.05 by hysteresis.
# Units SI; positions in the base frame (m, origin at the drive unit's centre of mass, x forward,
# y left, z up); bushing values and ring inertia in each mount's frame. Layout as b0.
name: b0m
description: >-
  Paper Model B0 with measured-style rubber: 240 kg drive unit on three identical 1 kg mounts, each
  a mass ring between two 6-DOF bushings whose translations follow a dynamic-stiffness table
  (storage and loss factor from 5 Hz to 2 kHz, fitted as a causal Prony model), excited by a
  1–1000 Hz chirp torque about x.
gravity: true
drive_unit:
  mass: 240.0
  inertia: {xx: 4.044, yy: 16.702, zz: 16.068}
  center_of_mass: [0.0, 0.0, 0.0]
mounts:
  - name: mount_1                      # front, near the centreline, low
    position: [0.32, 0.04, -0.12]
    mass: 1.0
    # A 1 kg rubber ring about 80 mm across: I ≈ m(r_o² + r_i²)/2 about its axis.
    inertia: &ring_inertia {xx: 7.0e-4, yy: 7.0e-4, zz: 1.0e-3}
    base_bushing: &bushing
      # Translations from the table (their `stiffness` is the table's value at 650 Hz, for the
      # undamped modes and the ideal structural model); rotations by hysteresis.
      stiffness: {x: 8.45e6, y: 8.45e6, z: 8.45e6, rx: 200.0, ry: 200.0, rz: 200.0}
      loss_factor: 0.05
      hysteresis: {band_hz: [5.0, 2000.0], reference_hz: 650.0}
      dynamic_stiffness:
        # frequency_hz, storage N/m, loss factor
        x: &rubber
          table:
            - [5, 7.30e6, 0.040]
            - [10, 7.45e6, 0.042]
            - [20, 7.60e6, 0.045]
            - [50, 7.80e6, 0.050]
            - [100, 7.98e6, 0.055]
            - [200, 8.17e6, 0.060]
            - [500, 8.38e6, 0.067]
            - [650, 8.45e6, 0.070]
            - [1000, 8.68e6, 0.075]
            - [2000, 9.20e6, 0.085]
        y: *rubber
        z: *rubber
    unit_bushing: *bushing
  - name: mount_2                      # rear left, high
    position: [-0.22, 0.30, -0.02]
    mass: 1.0
    inertia: *ring_inertia
    base_bushing: *bushing
    unit_bushing: *bushing
  - name: mount_3                      # rear right, low
    position: [-0.26, -0.28, -0.14]
    mass: 1.0
    inertia: *ring_inertia
    base_bushing: *bushing
    unit_bushing: *bushing
excitation:
  - component: torque.x
    signal: {type: chirp, f0_hz: 1.0, f1_hz: 1000.0, duration_s: 10.0, amplitude: 10.0}
