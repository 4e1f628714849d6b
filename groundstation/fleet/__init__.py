"""Fleet layer: links and sessions to cars, script compilation, dispatch, monitoring and run records.

Cores are sans-IO and take their clock from the caller (`poll(now)`), so the same code runs on the
wall clock in the lab and on the HIL's simulated clock. See README.md in this folder for the API.
"""
