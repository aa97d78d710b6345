"""Pictures for people: contact sheets of views (and, later, trajectory pages and heatmaps)."""

from think3d.viz.sheet import CANONICAL_VIEWS, CanonicalView, contact_sheet

__all__ = ["CANONICAL_VIEWS", "CanonicalView", "contact_sheet"]
