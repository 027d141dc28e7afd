"""
The model-predictive controller of the ICM state.

``problem`` the prediction over the horizon, ``costs`` the cost terms, ``gauss_newton`` the
default solver, ``paper`` the paper's gradient method, ``convergence`` how close a solver
gets to each problem's minimum, ``controller`` the ICM controller (``Mpc``) that puts them
together.
"""
