"""Views: matplotlib figures and animations of logs, sweeps and studies; no physics."""
