"""Builders of SSP test archives, written from the SSP 1.0/2.0 standard (not copied from any
tool's test suite): SSD/SSV/SSM text, zip archives, and the SspTestBlock FMU."""
