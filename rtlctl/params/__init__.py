"""Return-mode parameters: PX4 metadata, file formats, validated all-or-nothing upload."""
