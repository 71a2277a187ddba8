"""The shipped study files (package data ``wmr_cosim.studies``); ``wmr-cosim examples DIR`` copies them."""
