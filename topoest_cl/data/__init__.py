"""Sample data shipped with topoest_cl."""
