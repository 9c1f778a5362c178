"""Readers and writers for the on-disk formats (DON layout, BOP layout, images, models)."""
