# Model A1 of Zeng, Liette, Noll & Singh (SAE Int. J. Alt. Power. 4(2), 2015), Table 2.
# Units SI; positions in the base frame (m); bushing values in each mount's frame.
name: a1
description: >-
  Paper Model A1: Model A0 with the mounts retuned at unchanged stiffness (design-mount) to
  533 Hz (mount_1, 1.5 kg) and 923 Hz (mount_2, 0.5 kg). Force excitation on the unit.
  Expected: peaks split to 533 and 923 Hz; better isolation than A0 from about 561 to 812 Hz.
gravity: true
drive_unit:
  mass: 240.0
  inertia: {xx: 4.044, yy: 16.702, zz: 16.068}
  center_of_mass: [0.0, 0.0, 0.0]
  locked: [x, y, rx, ry, rz]          # Model A is one translation
mounts:
  - name: mount_1
    position: [0.25, 0.0, -0.10]
    mass: 1.5                        # 2k/(2π·533 Hz)² ≈ 1.498 kg
    inertia: &ring_inertia {xx: 7.0e-4, yy: 7.0e-4, zz: 1.0e-3}
    locked: &z_only [x, y, rx, ry, rz]
    base_bushing: &element
      stiffness: {x: 8.4e6, y: 8.4e6, z: 8.4e6, rx: 200.0, ry: 200.0, rz: 200.0}
      # c = η k / ω at 600 Hz: 0.05 · 8.4e6 / (2π · 600) ≈ 112 N·s/m.
      damping: {x: 112.0, y: 112.0, z: 112.0, rx: 2.65e-3, ry: 2.65e-3, rz: 2.65e-3}
      loss_factor: 0.05
    unit_bushing: *element
  - name: mount_2
    position: [-0.25, 0.0, -0.10]
    mass: 0.5                        # 2k/(2π·923 Hz)² ≈ 0.4995 kg
    inertia: *ring_inertia
    locked: *z_only
    base_bushing: *element
    unit_bushing: *element
excitation:
  - component: force.z
    signal: {type: chirp, f0_hz: 1.0, f1_hz: 1000.0, duration_s: 10.0, amplitude: 100.0}
simulation:
  # The retuned 923 Hz mount mode needs 10 rapier substeps per tick for 0.1 % frequency accuracy
  # (symplectic Euler's dispersion (ωh/n)²/24 is 0.137 % at 8).
  substeps: 10
