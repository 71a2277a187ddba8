"""The shipped system files (package data ``wmr_cosim.systems``); ``wmr-cosim examples DIR`` copies them."""
