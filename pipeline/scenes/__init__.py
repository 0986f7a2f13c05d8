"""Scene descriptions shared by the stages: the plugin tree, Mitsuba 3 XML and USD, legacy import.

- ``model``: the scene tree (Mitsuba's own data model: plugins with typed properties).
- ``mitsuba_xml``: read and write Mitsuba 3 XML.
- ``legacy``: translate legacy Mitsuba 0.6 XML to Mitsuba 3 XML, with warnings.
- ``usd``: write and read USD (usd-core).
- ``checks``: validation of a scene (emitters, camera, values, files).
"""
