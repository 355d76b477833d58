"""Furniture family: stage ``furniture.annotate`` (SPEC §3, thesis §5.2.2).

Stage:
- ``furniture.annotate`` — ``furniture_annotation``: procedural or ingested furniture,
  workspaces, camera regions, lambda_o and lambda_i; one unit per furniture unit.

Algorithms (one module each):
- ``procedural_furniture`` — seeded box-built tables and shelves;
- ``workspaces`` — object workspaces from a furniture mesh alone;
- ``camera_regions`` — robot-based camera sampling spaces (Fig. 5.8).
"""
