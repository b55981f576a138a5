"""A strict structural check of GeoJSON (RFC 7946) and of where a culvert's findings land."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest


def check_geojson(gj: dict[str, Any], scene: Any) -> None:
    """RFC 7946, strictly: a FeatureCollection of Features with Point/LineString geometries,
    positions [lon, lat] in range, no 'crs' member; and the places are right: the portal at
    the site, a finding x metres along the azimuth (north here) x metres from it."""
    assert gj["type"] == "FeatureCollection" and "crs" not in gj
    assert isinstance(gj["features"], list) and gj["features"]
    site = scene.config.site
    for f in gj["features"]:
        assert f["type"] == "Feature" and isinstance(f["properties"], dict)
        g = f["geometry"]
        coords = [g["coordinates"]] if g["type"] == "Point" else g["coordinates"]
        assert g["type"] in ("Point", "LineString")
        assert g["type"] != "LineString" or len(coords) >= 2
        for lon, lat in coords:
            assert -180 <= lon <= 180 and -90 <= lat <= 90
        if "id" in f:
            assert isinstance(f["id"], str | int)
        json.dumps(f, allow_nan=False)  # no NaN in a GeoJSON document
    barrel = gj["features"][0]["geometry"]["coordinates"]
    assert barrel[0] == pytest.approx([site.portal_lon_deg, site.portal_lat_deg], abs=1e-7)
    for f in gj["features"][1:]:
        lon, lat = f["geometry"]["coordinates"]
        north = math.radians(lat - site.portal_lat_deg) * 6_371_008.8
        assert north == pytest.approx(f["properties"]["distance_m"], abs=0.02)
        east = math.radians(lon - site.portal_lon_deg) * 6_371_008.8 * math.cos(math.radians(lat))
        assert abs(east) <= scene.radius_m + 1e-3  # offset to its side of the wall, no more
