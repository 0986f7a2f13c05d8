"""Translate legacy Mitsuba 0.6 scene XML (``<scene version="0.x.y">``) into Mitsuba 3 XML.

``translate_legacy(path)`` returns the Mitsuba 3 XML text (version 3.0.0, loadable by
``mitsuba.load_file`` with the ``llvm_ad_rgb`` variant), one warning per thing that could not be
carried over exactly (``<file>:<line>: what happened``) and the absolute paths of the files the
translated scene references. File names stay relative to the source scene's folder, as written in
the source, so the XML is meant to be saved next to the source scene (or next to links to its
files). Only ``xml.etree.ElementTree``/``xml.parsers.expat`` and the standard library are used.

Translation rules (0.6 -> Mitsuba 3; each change of meaning or removal is warned about):

- Parameters: ``<default>`` values and ``$name`` references are substituted, then dropped
  (unresolved ``$name``: warned, left in place). ``<include>`` files are inlined.
- Names: camelCase -> snake_case (``toWorld`` -> ``to_world``, ``intIOR`` -> ``int_ior``, ...);
  every property is checked against the Mitsuba 3 plugin's parameters; unknown ones are dropped.
- Colours: ``srgb`` (and ``#rrggbb``) -> linear ``rgb``; one-number ``spectrum`` kept as a uniform
  spectrum, ``wavelength:value`` lists kept; three-number ``spectrum`` -> ``rgb`` (a 3-sample 0.6
  build stored RGB); ``blackbody`` -> ``rgb`` (Mitsuba 3's rgb variants cannot evaluate it).
- Integrators: ``path``/``volpath``/``direct``/``ptracer`` kept (``volpath_simple`` -> volpath);
  ``sppm``, ``bdpt``, ``pssmlt``, ``mlt``, ``erpt``, ``photonmapper``, ``ppm``, ``vpl``, ``ao``, ...
  -> ``path`` (``volpath`` if the scene has media) with the same ``max_depth``; wrappers
  (``irrcache``, ``adaptive``, ``multichannel``) -> their nested integrator.
- BSDFs: ``ward``/``phong`` -> sum of a diffuse and a Beckmann microfacet lobe: ``roughconductor``
  (``material="none"``, tinted) when the diffuse part is 0, ``diffuse`` when the specular part is
  0, ``blendbsdf`` of both when both are constants (the lobe albedos are kept), else
  ``roughplastic`` (``nonlinear`` false); Phong ``alpha = sqrt(2 / (exponent + 2))``.
  ``roughdiffuse`` -> ``diffuse``. ``dielectric``/``conductor``/``plastic`` with ``alpha``/
  ``distribution`` -> rough variants; distributions ``phong``/``as`` -> ``beckmann``.
  ``coating`` over ``diffuse`` -> ``(rough)plastic``, over anything else -> ``blendbsdf`` with a
  mirror weighted by the normal-incidence Fresnel reflectance. ``mixturebsdf`` -> nested
  ``blendbsdf``. Conductors: ``extEta`` folded into ``eta``/``k``; the 0.6 default material ``Cu``
  is made explicit. ``twosided`` around a transmissive BSDF is removed (Mitsuba 3 forbids it).
- Textures: ``bitmap`` ``gamma`` -1/2.2 -> sRGB (``raw`` false), 1 -> ``raw`` true;
  ``filterType`` ``ewa``/``trilinear`` -> ``bilinear``; ``wrapMode(U/V)`` -> ``wrap_mode``
  (``zero``/``one`` -> ``clamp``); ``u/voffset``, ``u/vscale`` -> ``to_uv``; a missing image file
  is an InputError (``missing_textures="grey"``: a uniform grey, warned). ``scale`` texture:
  folded into constants / ``bumpmap`` ``scale``, else dropped.
  ``vertexcolors`` -> ``mesh_attribute``.
- Shapes: ``maxSmoothAngle`` dropped (the file's normals are used; without normals in the file,
  ``face_normals`` when the angle is <= 45 degrees). Unknown shapes (``hair``, ...) dropped.
- Sensors/films: ``perspective`` keeps ``focus_distance`` (Mitsuba 3 accepts it);
  ``thinlens`` without an aperture and ``perspective_rdist`` -> ``perspective``;
  ``telecentric`` -> ``orthographic``; ``banner``, ``attachLog``, film ``gamma`` etc. dropped;
  ``ldrfilm``/``tiledhdrfilm``/``mfilm`` -> ``hdrfilm``; ``halton``/``hammersley``/``sobol``
  -> ``ldsampler``.
- Emitters: renamed properties, ``samplingWeight`` dropped. ``sunsky``/``sun``/``sky`` ->
  Mitsuba 3 ``sunsky`` (time/location/turbidity kept, ``sunRadiusScale`` -> ``sun_aperture``,
  0.6 default albedo 0.15 made explicit, ``to_world`` composed with the y-up -> z-up frame change
  so that the sun lands where 0.6 put it).
- Media: ``sigmaA``/``sigmaS`` -> ``sigma_t``/``albedo``; unknown phase functions -> isotropic.
- Anything else: kept if Mitsuba 3 has the plugin/property, otherwise dropped (BSDFs and textures
  replaced by grey ``diffuse``/uniform so references still resolve); references to dropped
  objects are dropped.

The package splits the translator by concern: ``parsing`` (XML, includes, defaults), ``tables``
(the Mitsuba 3 plugins' parameters), ``params`` (typed properties), ``plugin`` (one plugin being
translated), one module of handlers each for ``sensors``, ``bsdfs``, ``textures``, ``shapes``,
``emitters`` and ``media``, and ``translator``, which puts them together.
"""

from __future__ import annotations

from pipeline.scenes.legacy.parsing import is_legacy_xml
from pipeline.scenes.legacy.translator import LegacyTranslation, translate_legacy

__all__ = ["LegacyTranslation", "is_legacy_xml", "translate_legacy"]
