<?xml version="1.0" encoding="utf-8"?>
<!-- A closed room lit by a small bright light behind a wall with a slit: most of what the camera
     sees is lit indirectly. Render with the learned guiding plugin:
         python -m pipeline render --scene examples/learned-guiding.xml --out /tmp/room.exr -->
<scene version="3.0.0">
    <integrator type="learned_guiding">
        <integer name="max_depth" value="6"/>
        <boolean name="nee" value="true"/>
        <float name="alpha_max" value="0.5"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="60"/>
        <transform name="to_world">
            <lookat origin="0, 1, 3.4" target="0, 1, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="16"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/>
            <integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.75, 0.75, 0.75"/></bsdf>
    <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.7, 0.2, 0.15"/></bsdf>

    <!-- The room: a 4 x 2 x 4 box (floor, ceiling, back, left, right, front walls). -->
    <shape type="rectangle"><transform name="to_world"><scale value="2, 2, 1"/><rotate x="1" angle="-90"/></transform><ref id="white"/></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="2, 2, 1"/><rotate x="1" angle="90"/><translate y="2"/></transform><ref id="white"/></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="2, 1, 1"/><translate y="1" z="-2"/></transform><ref id="white"/></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="2, 1, 1"/><rotate y="1" angle="90"/><translate x="-2" y="1"/></transform><ref id="red"/></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="2, 1, 1"/><rotate y="1" angle="-90"/><translate x="2" y="1"/></transform><ref id="white"/></shape>
    <shape type="rectangle"><transform name="to_world"><scale value="2, 1, 1"/><rotate y="1" angle="180"/><translate y="1" z="3.6"/></transform><ref id="white"/></shape>

    <!-- A partition at x = 1.2 from floor to ceiling, with a 10 cm slit at its top. -->
    <shape type="cube"><transform name="to_world"><scale value="0.02, 0.9, 2"/><translate x="1.2" y="0.9"/></transform><ref id="white"/></shape>

    <!-- The small bright light behind the partition, facing the back of it. -->
    <shape type="sphere">
        <point name="center" x="1.7" y="0.4" z="0"/>
        <float name="radius" value="0.05"/>
        <emitter type="area"><rgb name="radiance" value="2000, 1800, 1500"/></emitter>
    </shape>
</scene>
