# square as a map_server map, written by bevnav (bevnav.sim.occupancy.write_map)
image: square.pgm
resolution: 0.05
origin: [-5.499456, -5.500133, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
bevnav:
  height: 2.0
  spawn:
    region: [-4.5, 4.5, -4.5, 4.5]
    forbidden:
    - [-6.2, -3.8, 3.8, 6.2]
    - [-2.7, -1.3, -0.2, 4.7]
    - [-4.2, -0.3, 1.3, 2.7]
    - [-4.2, -0.8, -4.2, -2.3]
    - [-3.7, -1.3, -2.7, -0.8]
    - [0.8, 4.2, -3.2, -1.8]
    - [2.5, 4.0, -3.2, 0.7]
    - [3.8, 6.2, -4.2, -3.3]
    - [1.3, 4.2, 1.5, 3.7]
    - [-7.2, -3.0, -1.5, 0.5]
    yaw_range: [-3.141593, 3.141593]
    clearance: 0.1
    goal_distance: [1.0, 15.0]
    max_tries: 1000
    start_yaw: given
  random_boxes:
    count: 4
    size: [0.5, 0.4, 0.3]
    yaw: 0.0
    region: [-4.5, 4.5, -4.5, 4.5]
    min_dist_start: 1.5
    min_dist_goal: 1.5
  waypoint:
  - {id: centre_x_a, x: 0.0, y: -4.5, r: 0.5}
  - {id: centre_x_b, x: 0.0, y: 4.4, r: 0.5}
  - {id: north_a, x: -3.4, y: 4.4, r: 0.5}
  - {id: north_b, x: 4.5, y: 4.4, r: 0.5}
  - {id: south_a, x: -4.4, y: -4.6, r: 0.5}
  - {id: south_b, x: 3.6, y: -4.6, r: 0.5}
  - {id: east_a, x: 4.6, y: -3.0, r: 0.5}
  - {id: east_b, x: 4.6, y: 4.4, r: 0.5}
  - {id: centre_y_a, x: -1.6, y: 0.9, r: 0.5}
  - {id: centre_y_b, x: 4.4, y: 0.9, r: 0.5}
  - {id: west_a, x: -4.5, y: 0.4, r: 0.5}
  - {id: west_b, x: -4.5, y: 3.6, r: 0.5}
  pedestrian_group:
  - x: 0.0
    y: -0.05
    n: 4
    dx: 0.3
    dy: 3.0
    waypoints: [centre_x_a, centre_x_b]
  - x: 0.55
    y: 4.4
    n: 4
    dx: 3.0
    dy: 0.3
    waypoints: [north_a, north_b]
  - x: -0.4
    y: -4.6
    n: 4
    dx: 3.0
    dy: 0.3
    waypoints: [south_a, south_b]
  - x: 4.6
    y: 0.7
    n: 4
    dx: 0.3
    dy: 3.0
    waypoints: [east_a, east_b]
  - x: 1.4
    y: 0.9
    n: 4
    dx: 3.0
    dy: 0.3
    waypoints: [centre_y_a, centre_y_b]
  - x: -4.5
    y: 2.0
    n: 4
    dx: 0.3
    dy: 1.5
    waypoints: [west_a, west_b]
