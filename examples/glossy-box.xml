<?xml version="1.0"?>
<!-- Mitsuba's Cornell box with a polished floor (rough aluminium, alpha 0.05), a nearly
     mirror-like back wall (alpha 0.02) that shows the light's highlight, and a glossy plastic
     small box: where the fast preview's "f integrated over the leaf, L_i constant in it"
     breaks (paper Fig. 15). docs/applications.md compares it with the diffuse box
     (the built-in cornell-box of eval-scene). -->
<scene version="3.0.0">
    <sensor type="perspective">
        <string name="fov_axis" value="smaller"/>
        <float name="fov" value="39.3077"/>
        <transform name="to_world">
            <matrix value="-1 0 0 0  0 1 0 0  0 0 -1 3.9  0 0 0 1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="256"/><integer name="height" value="256"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/></bsdf>
    <bsdf type="diffuse" id="green"><rgb name="reflectance" value="0.105421, 0.37798, 0.076425"/></bsdf>
    <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.570068, 0.0430135, 0.0443706"/></bsdf>
    <bsdf type="roughconductor" id="polished">
        <string name="material" value="Al"/><float name="alpha" value="0.05"/>
    </bsdf>
    <bsdf type="roughplastic" id="glossy"><float name="alpha" value="0.08"/></bsdf>
    <bsdf type="roughconductor" id="mirror-like">
        <string name="material" value="Al"/><float name="alpha" value="0.02"/>
    </bsdf>
    <shape type="rectangle">
        <transform name="to_world"><matrix value="0.23 0 0 0  0 0 -0.19 0.99  0 0.19 0 0.01  0 0 0 1"/></transform>
        <ref id="white"/>
        <emitter type="area"><rgb name="radiance" value="18.387, 13.9873, 6.75357"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><matrix value="1 0 0 0  0 0 1 -1  0 -1 0 0  0 0 0 1"/></transform>
        <ref id="polished"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><matrix value="1 0 0 0  0 0 -1 1  0 1 0 0  0 0 0 1"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><matrix value="1 0 0 0  0 1 0 0  0 0 1 -1  0 0 0 1"/></transform>
        <ref id="mirror-like"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><matrix value="0 0 -1 1  0 1 0 0  1 0 0 0  0 0 0 1"/></transform>
        <ref id="green"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><matrix value="0 0 1 -1  0 1 0 0  -1 0 0 0  0 0 0 1"/></transform>
        <ref id="red"/>
    </shape>
    <shape type="cube">
        <transform name="to_world"><matrix value="0.286891 0 -0.0877115 0.335  0 0.3 0 -0.7  0.0877115 0 0.286891 0.38  0 0 0 1"/></transform>
        <ref id="glossy"/>
    </shape>
    <shape type="cube">
        <transform name="to_world"><matrix value="0.28491 0 0.0939491 -0.33  0 0.61 0 -0.4  -0.0939491 0 0.28491 -0.28  0 0 0 1"/></transform>
        <ref id="white"/>
    </shape>
</scene>
