# Where the fast preview's treatment of glossy lobes breaks (paper Fig. 15): Mitsuba's Cornell
# box (diffuse) against the same box with a polished floor, a nearly mirror-like back wall and a
# glossy small box (examples/glossy-box.xml), the preview of the full field and of the indirect one, the learned
# and the GT field, against OIDN and the raw path-traced image. Fields are documented in
# pipeline/manifest/schema.py.
name: applications-glossy
seed: 11

render:
  variant: llvm_ad_rgb
  max_depth: 8

eval:
  scenes:
    - cornell-box
    - ../examples/glossy-box.xml
  # The paper's regime of the previews and irradiance (section 7.3: 16 spp): budgets in
  # samples of the path tracer on this film, 256 px wide, 5 repeats.
  width: 256
  reference_spp: 32768
  budget_spp: [16, 64]
  repeats: 5
  methods: [ours-preview, oracle-preview, ours-preview-indirect, oracle-preview-indirect,
            oidn-preview, pt-preview]
  nee: "on"
