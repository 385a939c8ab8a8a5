# A 4-robot ring with 4 bands and 4 arrivals on 8 coordinates (k = n): the formation `ukgen scaffold`
# wrote before issue 19 made scaffolds well-posed, kept because tests/test_fallback.py needs a spec
# whose random valid states often come near rank loss.
version: 1
name: ring4
description: >
  Scaffold: 4 point-mass robots in 2-D on a ring (ukgen scaffold formation --robots 4 --topology ring --dim 2).
  4 spacing bands d_min < |p_i - p_j| < d_max on neighbour pairs, 4 arrival constraints; targets = the initial formation turned by 30 degrees about its centroid and moved by (6, 4).

parameters:
  m1: 20
  m2: 21
  m3: 22
  m4: 20
  c1: 1.1
  c2: 1.1
  c3: 1.1
  c4: 1.1
  d_min: 1       # spacing band: d_min < |p_i - p_j| < d_max
  d_max: 4
  xt1: 7.224745
  yt1: 4.707107
  xt2: 5.292893
  yt2: 5.224745
  xt3: 4.775255
  yt3: 3.292893
  xt4: 6.707107
  yt4: 2.775255
  s_arr: 0.25      # arrival radius
  l_arr: 0.5       # arrival gain

formation:
  dim: 2
  robots:
    - {name: r1, mass: m1, damping: c1, position: [1.414214, 0], velocity: [0.5, 0.2702]}
    - {name: r2, mass: m2, damping: c2, position: [0, 1.414214], velocity: [0.3824, -0.0644]}
    - {name: r3, mass: m3, damping: c3, position: [-1.414214, 0], velocity: [0.085, -0.3687]}
    - {name: r4, mass: m4, damping: c4, position: [-0, -1.414214], velocity: [-0.2524, -0.4996]}

uncertainty:
  df: [0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t)]

constraints:
  - name: band_1_2
    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: d_min, upper: d_max}
  - name: band_2_3
    band: {d: (x2 - x3)**2 + (y2 - y3)**2, lower: d_min, upper: d_max}
  - name: band_3_4
    band: {d: (x3 - x4)**2 + (y3 - y4)**2, lower: d_min, upper: d_max}
  - name: band_1_4
    band: {d: (x1 - x4)**2 + (y1 - y4)**2, lower: d_min, upper: d_max}
  - name: arrive_r1
    arrival: {robot: r1, target: [xt1, yt1], radius: s_arr, gain: l_arr}
  - name: arrive_r2
    arrival: {robot: r2, target: [xt2, yt2], radius: s_arr, gain: l_arr}
  - name: arrive_r3
    arrival: {robot: r3, target: [xt3, yt3], radius: s_arr, gain: l_arr}
  - name: arrive_r4
    arrival: {robot: r4, target: [xt4, yt4], radius: s_arr, gain: l_arr}

controller:
  kappa: 50
  lambda: 0.1
  k1: 1
  k2: 0.3
  alpha0: 5
  phi_hat: [1]

simulation:
  t_final: 20
  dt: 0.001
