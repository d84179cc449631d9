# Model C1 of Zeng, Liette, Noll & Singh (SAE Int. J. Alt. Power. 4(2), 2015): 4-point, pairs retuned.
# Units SI; positions in the base frame (m, origin at the drive unit's centre of mass, x forward,
# y left, z up); bushing values and ring inertia in each mount's frame.
#
# Four mounts placed symmetrically about the centre of mass (mirror-symmetric about the x–z and y–z
# planes): torque about x then gives no total vertical force at all, only F_y.
# Pairs (mount_1, mount_3) front and (mount_2, mount_4) rear are mirror images across x–z.
name: c1
description: >-
  Paper Model C1: Model C0 with the front pair (mount_1, mount_3) at 0.5 kg and the rear pair (mount_2,
  mount_4) at 1.5 kg, each pair identical so the symmetry holds. Expected: total F_y peaks split and
  isolation improves over a band about 250 Hz wide.
gravity: true
drive_unit:
  mass: 240.0
  inertia: {xx: 4.044, yy: 16.702, zz: 16.068}
  center_of_mass: [0.0, 0.0, 0.0]
mounts:
  - name: mount_1                      # front left
    position: [0.28, 0.26, -0.12]
    mass: 0.5                         # front pair lighter
    inertia: &ring_inertia {xx: 7.0e-4, yy: 7.0e-4, zz: 1.0e-3}
    base_bushing: &bushing
      stiffness: {x: 8.4e6, y: 8.4e6, z: 8.4e6, rx: 200.0, ry: 200.0, rz: 200.0}
      damping: {x: 112.0, y: 112.0, z: 112.0, rx: 2.65e-3, ry: 2.65e-3, rz: 2.65e-3}
      loss_factor: 0.05
    unit_bushing: *bushing
  - name: mount_2                      # rear left
    position: [-0.28, 0.26, -0.12]
    mass: 1.5                         # rear pair heavier
    inertia: *ring_inertia
    base_bushing: *bushing
    unit_bushing: *bushing
  - name: mount_3                      # front right
    position: [0.28, -0.26, -0.12]
    mass: 0.5                         # front pair lighter
    inertia: *ring_inertia
    base_bushing: *bushing
    unit_bushing: *bushing
  - name: mount_4                      # rear right
    position: [-0.28, -0.26, -0.12]
    mass: 1.5                         # rear pair heavier
    inertia: *ring_inertia
    base_bushing: *bushing
    unit_bushing: *bushing
excitation:
  - component: torque.x
    signal: {type: chirp, f0_hz: 1.0, f1_hz: 1000.0, duration_s: 10.0, amplitude: 10.0}
simulation:
  # The retuned 923 Hz mount mode needs 10 rapier substeps per tick for 0.1 % frequency accuracy
  # (symplectic Euler's dispersion (ωh/n)²/24 is 0.137 % at 8).
  substeps: 10
