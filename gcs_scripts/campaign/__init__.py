"""Campaigns: many flights of one case over distributions of configuration and scenario (issue 9)."""
