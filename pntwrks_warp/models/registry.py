"""Names of the models a scene can run and where each lives (imported on first use, so the
scene schema can list them without importing Warp code)."""

MODEL_PATHS = {
    "tracers": "pntwrks_warp.models.tracers:ModelTracers",
    "heat": "pntwrks_warp.models.diffusion:ModelHeat",
}
MODEL_NAMES = tuple(MODEL_PATHS)
