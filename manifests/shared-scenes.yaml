# The four real legacy (Mitsuba 0.6) scenes of the project's shared development folder as base
# scenes. Needs ../shared/scenes beside the repository; paths are relative to this file.
name: shared-scenes
seed: 7

render:
  max_depth: 8

scenegen:
  image_width: 192
  image_height: 108
  preview_spp: 32
  scenes:
    - {base: ../../shared/scenes/veach-lamp/scene.xml, variants: 4}
    - {base: ../../shared/scenes/torus/scene.xml, variants: 4}
    - {base: ../../shared/scenes/sponza/scene.xml, variants: 4}
    - {base: ../../shared/scenes/living-room/scene.xml, variants: 4}

groundtruth:                # every base scene is an eval scene: all test
  splits:
    test: [veach-lamp, torus, sponza, living-room]

eval:                       # the equal-time table of the closing note of issue 5
  scenes:
    - ../../shared/scenes/veach-lamp/scene.xml
    - ../../shared/scenes/torus/scene.xml
    - ../../shared/scenes/sponza/scene.xml
    - ../../shared/scenes/living-room/scene.xml
  width: 80
  reference_spp: 65536
  budgets: [5, 15, 30]
