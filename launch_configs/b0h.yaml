# Model B0 of Zeng, Liette, Noll & Singh (SAE Int. J. Alt. Power. 4(2), 2015), 3-point mounting,
# with rubber's loss factor instead of viscous dashpots: every bushing holds η = 0.05 from 5 to
# 2000 Hz through a causal Prony fit (its storage stiffness equals 8.4 kN/mm at 650 Hz).
# Units SI; positions in the base frame (m, origin at the drive unit's centre of mass, x forward,
# y left, z up); bushing values and ring inertia in each mount's frame.
#
# The paper's mount locations are unpublished. These are a plausible EV layout: a front torque-reaction
# mount near the centreline and two rear mounts, one on each side at different heights and fore/aft
# positions. A 3-point layout cannot be mirror-symmetric about the x–z plane through the centre of
# mass, so torque about x leaks into the total vertical force — the paper's point about 3-point mounts.
name: b0h
description: >-
  Paper Model B0 with hysteretic rubber: 240 kg drive unit on three identical 1 kg mounts, each a
  mass ring between two 6-DOF bushings (8.4 kN/mm at 650 Hz, η 0.05 held over 5–2000 Hz by a
  causal, passive Prony fit), excited by a 1–1000 Hz chirp torque about x.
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
      # Small rotational stiffness, as in the paper: the unit's rotations are held by the lever arms.
      stiffness: {x: 8.4e6, y: 8.4e6, z: 8.4e6, rx: 200.0, ry: 200.0, rz: 200.0}
      loss_factor: 0.05
      hysteresis: {band_hz: [5.0, 2000.0], reference_hz: 650.0}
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
