# Model A0 of Zeng, Liette, Noll & Singh (SAE Int. J. Alt. Power. 4(2), 2015), Table 2.
# Units SI; positions in the base frame (m); bushing values in each mount's frame.
name: a0
description: >-
  Paper Model A0: a 240 kg drive unit free only in z on two identical 1 kg mounts, each a mass
  between two 8.4 kN/mm elements (loss factor 0.05). Force excitation on the unit.
  Expected: drive-unit mode 29.7 Hz, mount modes 652.3 and 653.0 Hz.
gravity: true
drive_unit:
  mass: 240.0
  inertia: {xx: 4.044, yy: 16.702, zz: 16.068}
  center_of_mass: [0.0, 0.0, 0.0]
  locked: [x, y, rx, ry, rz]          # Model A is one translation
mounts:
  - name: mount_1
    position: [0.25, 0.0, -0.10]
    mass: 1.0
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
    mass: 1.0
    inertia: *ring_inertia
    locked: *z_only
    base_bushing: *element
    unit_bushing: *element
excitation:
  - component: force.z
    signal: {type: chirp, f0_hz: 1.0, f1_hz: 1000.0, duration_s: 10.0, amplitude: 100.0}
