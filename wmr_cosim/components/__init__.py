"""The maths of every block, pure Python and numpy, importable and testable without FMI.

``plant`` (the reduced 5-DOF WMR model), ``controllers`` (RAC, AFC, IAFC, Fierro & Lewis, DOB),
``fuzzy`` (the Mamdani IN estimator), ``trajectories``, ``disturbances``, ``kinematics``,
``metrics`` (Table 1's deviations), ``parameters`` (one definition of each parameter, with its
unit), ``hil`` (the hardware link's protocol and state machines), ``closed_loop`` (the
in-process loop of the paper's Fig. 2) and ``docs`` (the parameter tables of docs/).
Every FMU bundles a copy of this package (``wmr_cosim.fmus.build``).
"""

# The top-level components/ of a checkout is a symlink into wmr_cosim/: imported as "components"
# from the checkout's root it would be a second copy of every module.
if __name__ == "components":
    raise ImportError("import wmr_cosim.components, not components: the top-level components/ "
                      "is a view of wmr_cosim/components/ (README, Layout)")
