"""Names of the models a scene can run and where each lives (imported on first use, so the
scene schema can list them without importing Warp code)."""

MODEL_PATHS = {
    "tracers": "pntwrks_warp.models.tracers:ModelTracers",
    "heat": "pntwrks_warp.models.diffusion:ModelHeat",
    "poisson": "pntwrks_warp.models.poisson:ModelPoisson",
    "advection_diffusion": "pntwrks_warp.models.transport:ModelAdvectionDiffusion",
    "reaction_diffusion": "pntwrks_warp.models.transport:ModelReactionDiffusion",
    "burgers": "pntwrks_warp.models.transport:ModelBurgers",
    "level_set": "pntwrks_warp.models.levelset:ModelLevelSet",
    "cahn_hilliard": "pntwrks_warp.models.phasefield:ModelCahnHilliard",
    "allen_cahn": "pntwrks_warp.models.phasefield:ModelAllenCahn",
    "dendrite": "pntwrks_warp.models.phasefield:ModelDendrite",
    "wcsph": "pntwrks_warp.models.wcsph:ModelWCSPH",
    "navier_stokes": "pntwrks_warp.models.navier_stokes:ModelNavierStokes",
    "lagrangian_ns": "pntwrks_warp.models.lagrangian_ns:ModelLagrangianNS",
    "artificial_compressibility": "pntwrks_warp.models.artificial_compressibility:ModelArtificialCompressibility",
    "solid": "pntwrks_warp.models.solid:ModelSolid",
    "elasticity": "pntwrks_warp.models.elasticity:ModelElasticity",
}
MODEL_NAMES = tuple(MODEL_PATHS)
