"""Other FMI hosts: drivers that run our FMUs and SSP archives in libcosim and ecos
(:mod:`.drivers`, used by the interoperability tests), and the environment a native C/C++
host needs to load a pythonfmu FMU (:mod:`.env`, ``wmr-cosim host-env``)."""
