"""Campaigns: profile x aircraft x IMU class x scheme x seed x outage matrices, run on the
local cores or a Dask cluster, recorded on disk and in the results history.

    from harness.campaign import load_matrix, run_campaign
    m = load_matrix("trajectories/nightly.toml")
    outcome = run_campaign(m, "runs/campaign-nightly", history=History("runs/history.sqlite"))
"""
from harness.campaign.matrix import FlightSpec, Matrix, RunSpec, Threshold, load_matrix
from harness.campaign.runner import CampaignOutcome, run_campaign

__all__ = ["CampaignOutcome", "FlightSpec", "Matrix", "RunSpec", "Threshold", "load_matrix",
           "run_campaign"]
