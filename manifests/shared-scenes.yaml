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
