# Example omnirig scene file (format omnirig-scene/1): a small courtyard around the rig.
# It uses every feature of the format; docs/scene-format.md explains each key.
#
# The mesh and image assets under assets/ are generated procedurally (no binary files are
# committed).  To get a loadable copy:   python -m scenes.examples /tmp/example
# then:   scenes.load_scene_file("/tmp/example/example_scene.yaml", rng)
#
# Coordinates are metres in the project frame (X right, Y down, Z forward; "up" is -Y),
# because up_axis is "-y".  The rig stands 1.5 m above the ground (ground plane at y = +1.5).
format: omnirig-scene/1
name: example_courtyard
description: Courtyard with primitives, mesh files, image and procedural textures, all light types.
up_axis: "-y"
film_gain: 1.2
bounds: [[-30, -30, -30], [30, 30, 30]]

rig:
  transform:
    rotate_deg: [0, {uniform: [-10, 10]}, 0]   # a random yaw per frame
  radius_m: 0.6          # default rig: cameras at (0,0,r), (r,0,0), (0,0,-r), (-r,0,0)
  clearance_m: 0.3       # no geometry closer than this to any camera centre

textures:
  bricks:
    procedural: bricks
    resolution: 256
    seed: 7              # fixed seed: the same bricks in every frame
    rows: 12
    cols: 4
    colors: ["#8c3b2a", "#d0c8b8"]
  grass:
    procedural: perlin
    resolution: 256      # no seed: a new pattern every frame, drawn from the rng
    colors: ["#2f4f1f", "#7a9a40"]
  label:
    file: assets/label.png
    max_resolution: 512

materials:
  brick_wall: {type: diffuse, texture: bricks}
  lawn: {type: diffuse, texture: grass}
  painted_metal: {type: plastic, albedo: "#3060c0", roughness: 0.2, ior: 1.5}
  steel: {type: conductor, metal: Al, roughness: 0.15}
  mirror: {type: conductor, metal: none}
  glass: {type: dielectric, ior: 1.5}
  poster: {type: diffuse, texture: label}

objects:
  - name: ground
    shape: plane                      # size [x, z]; faces up (-Y)
    size: [40, 40]
    transform: {translate: [0, 1.5, 0]}
    material: lawn
    semantic_class: ground
    uv_scale_m: 2.0                   # one texture repeat every 2 m
  - name: back_wall
    shape: box
    size: [12, 5, 0.3]
    transform: {translate: [0, -1.0, 8]}
    material: brick_wall
    semantic_class: wall
    uv_scale_m: 2.0
  - name: poster
    shape: plane
    size: [1.6, 1.0]
    transform: {translate: [0, -0.5, 7.84], rotate_deg: [90, 0, 0]}   # stands on the wall, facing the rig
    material: poster
    uv_mapping: fit                   # exactly one copy of the image
    semantic_class: decoration
  - name: pillar
    shape: cylinder                   # axis vertical, centred on its origin
    radius: 0.25
    height: 4
    transform: {translate: [{uniform: [-3, 3]}, -0.5, 5]}
    material: painted_metal
    semantic_class: pole
  - name: ball
    shape: sphere
    radius: 0.5
    subdivisions: 3
    transform: {translate: [-3, 1.0, 3]}
    material: steel
    tags: [glossy]
  - name: donut
    shape: torus
    major_radius: 0.6
    minor_radius: 0.2
    transform: {translate: [3, 0.5, 3], rotate_deg: [90, 0, 0]}
    material: {type: diffuse, texture: {procedural: checker, n: 8, seed: 1}}
  - name: pill
    shape: capsule
    radius: 0.2
    height: 0.8
    transform: {translate: [3, 0.9, -3]}
    material: {type: diffuse, albedo: [0.8, 0.2, 0.2]}   # no texture: tagged textureless
  - name: traffic_cone
    shape: cone                       # base at the origin, apex up
    radius: 0.3
    height: 0.7
    transform: {translate: [-3, 1.5, -3]}
    material:
      type: diffuse
      texture: {procedural: stripes, direction: horizontal, n: 6, colors: ["#ff6000", "#ffffff"]}
    uv_mapping: cylindrical
    uv_scale_m: 0.3
  - name: rod
    shape: cylinder
    radius: 0.01
    height: 3
    transform: {translate: [1.5, 0, 1.5]}
    material: steel
    semantic_class: thin
    tags: [thin]
  - name: mirror_panel
    shape: box
    size: [2, 2, 0.02]
    transform: {translate: [-6, 0, 0], rotate_deg: [0, 90, 0]}
    material: mirror
    semantic_class: mirror
    tags: [mirror]
  - name: window_pane
    shape: box
    size: [1.5, 1.5, 0.01]
    transform: {translate: [6, 0, 0], rotate_deg: [0, 90, 0]}
    material: glass
    semantic_class: glass
    tags: [glass]
  - name: crate                       # OBJ with texture coordinates, modelled in cm with Y up
    shape: mesh
    file: assets/crate.obj
    units: cm
    up_axis: "+y"
    origin: bottom                    # lowest point at the origin: the transform puts it on the ground
    transform:
      translate: [{uniform: [-2.5, 2.5]}, 1.5, {uniform: [-6, -4]}]
      rotate_deg: [0, {uniform: [0, 360]}, 0]
    material: {type: diffuse, texture: {procedural: wood, rings: 8}}
    uv_mapping: file                  # use the UVs stored in the OBJ
    repeat: 3                         # crate_0, crate_1, crate_2, each with its own random pose
    probability: 0.9                  # each copy is kept with this probability
  - name: statue                      # binary PLY in metres, Z up
    shape: mesh
    file: assets/statue.ply
    up_axis: "+z"
    origin: bottom
    transform: {translate: [-5, 1.5, 5], scale: {uniform: [0.8, 1.2]}}
    material: steel
  - name: bollard                     # STL in millimetres, Z up
    shape: mesh
    file: assets/bollard.stl
    units: mm
    up_axis: "+z"
    origin: bottom
    transform: {translate: [5, 1.5, 5]}
    material: painted_metal
    semantic_class: pole
  - name: chair                       # GLB (glTF binary, Y up) with its own texture and UVs
    shape: mesh
    file: assets/chair.glb
    up_axis: "+y"
    origin: bottom
    transform: {translate: [0, 1.5, {choice: [-3.5, 3.5]}], rotate_deg: [0, {uniform: [0, 360]}, 0]}
    material: file                    # the material stored in the GLB
    semantic_class: furniture
    instance_id: 100                  # explicit ids are kept; the others get the lowest free ids

lights:
  - type: sun
    elevation_deg: {uniform: [20, 60]}   # or direction: [x, y, z] towards the sun
    azimuth_deg: 30                      # from +Z towards +X
    irradiance: 3.0                      # W/m^2 (scalar = grey)
  - type: environment
    radiance: 1.0                        # multiplies the sky image
    sky: {zenith: [0.1, 0.2, 0.5], horizon: [0.5, 0.6, 0.8], ground: [0.1, 0.1, 0.1], resolution: 64}
  - type: point
    position: [0, -2.5, 0]
    intensity: [20, 20, 20]              # W/sr
  - type: area                           # an emissive rectangle (an object of class "light")
    name: lamp_panel
    size: [1.0, 0.5]                     # [x, z]; emits downwards (+Y) before the transform
    transform: {translate: [0, -3.0, 3]}
    radiance: [6, 6, 5]                  # W/(m^2 sr)
