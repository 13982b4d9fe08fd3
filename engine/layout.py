"""Provides the column layouts of the engine's flat tables, shared by the builder and the kernels.

The kernels freeze these constants at compile time; their Numba caches are stamped with a hash of
this file and the other kernel sources (engine.jit), so a change here recompiles them.
"""

# Voxel-material table `mat_voxel` (n_materials, MV_COLS), float64 holding float32-rounded values
# as Voxelyze keeps them (physics.md section 0, "Precision").
MV_MASS = 0  # kg, rho s^3
MV_INV_MASS = 1
MV_INERTIA = 2  # kg m^2, m s^2 / 6
MV_INV_INERTIA = 3
MV_SQRT_MASS = 4
MV_ZETA_INT = 5  # bond damping ratio of this voxel's material
MV_C_GLOBAL_LIN = 6  # zeta_g * 2 sqrt(m E s)
MV_C_GLOBAL_ROT = 7  # zeta_g * 2 sqrt(I E s^3)
MV_K_PEN = 8  # 2 E s, floor and contact stiffness
MV_C_COLL = 9  # zeta_c * 2 sqrt(m E s)
MV_MU_S = 10
MV_MU_K = 11
MV_CTE = 12
MV_WEIGHT = 13  # N, m g (float32)
MV_E = 14
MV_C_BOND = 15  # 2 sqrt(m) zeta / dt, bond damping per unit bond-frame velocity (set with dt)
MV_NU = 16  # Poisson's ratio in the volume effects (0 unless the scene has them, section 11.3)
MV_CVXS_CONTACT = 17  # 1 if the voxel's robot uses the CVXS self-contact (Scene.collision_model "cvxs")
MV_CVXS_STRAIN = 18  # 1 if the voxel's robot strains its links over the nominal size (Scene.bond_strain "cvxs")
MV_CVXS_BOND_MODE = 19  # 1 if the voxel's robot switches link modes by the CVXS rule (Scene.bond_mode "cvxs")
MV_COLS = 20

# Link-material table `mat_link` (n_link_materials, ML_COLS): the composite of two voxel materials.
ML_E = 0  # Pa, harmonic mean (springs in series)
ML_A1 = 1
ML_A2 = 2
ML_B1 = 3
ML_B2 = 4
ML_B3 = 5
ML_SA1 = 6  # sqrt(a1)
ML_SA2 = 7  # sqrt(a2 L^2 / 6)
ML_SB1 = 8  # sqrt(b1)
ML_SB2 = 9  # sqrt(b2 L / 2)
ML_SB3 = 10  # sqrt(b3 L^2 / 6)
ML_FAIL_STRAIN = 11  # -1 = never fails
ML_AREA = 12  # m^2, nominal transverse area s^2
ML_NU = 13  # composite Poisson's ratio in the stress law (0 unless the scene has volume effects)
ML_EHAT = 14  # Pa, E / ((1 - 2 nu)(1 + nu)) of the composite (= ML_E when ML_NU is 0)
ML_NPTS = 15  # points of the composite stress-strain curve incl. (0, 0); 0: linear (no plasticity)
ML_CURVE = 16  # the curve: strain j at ML_CURVE + j, stress j at ML_CURVE + MAX_CURVE_POINTS + j
MAX_CURVE_POINTS = 32
ML_COLS = ML_CURVE + 2 * MAX_CURVE_POINTS

# Per-link state `link_state` (n_links, LS_COLS): bond-frame kinematics kept from the last step.
LS_POS2 = 0  # 3 columns: pos2 (x has the rest length subtracted)
LS_ANG1 = 3  # 3 columns: rotation vector of the neg end
LS_ANG2 = 6  # 3 columns: rotation vector of the pos end
LS_STRAIN = 9
LS_MAX_STRAIN = 10
LS_COLS = 11
# Columns that only scenes with F_POISSON or F_NONLINEAR have (their link_state is LS_COLS_FULL wide).
LS_AREA = 11  # m^2, transverse area of the volume effects (float32; s^2 at reset)
LS_TSUM = 12  # transverse strain sum of the volume effects (float32)
LS_OFFSET = 13  # plastic strain offset of a nonlinear link (section 12)
LS_COLS_FULL = 14

# Link flags `link_flags` (n_links,) int64 bits.
LF_LARGE = 1  # large-angle mode (links start small)
LF_VEL_VALID = 2  # damping may use the finite differences
LF_FAILED = 4

# Per-voxel external data `voxel_ext` (n_voxels, VE_COLS), global frame.
VE_FORCE = 0  # 3 columns, N
VE_MOMENT = 3  # 3 columns, N m
VE_DISP = 6  # 3 columns, m, prescribed translation on fixed DOFs
VE_ROT = 9  # 3 columns, rad, prescribed rotation vector on fixed DOFs
VE_COLS = 12

# Per-robot parameters `robot_param` (n_robots, RP_COLS).
RP_DT = 0
RP_GRAVITY = 1  # 1 if gravity is on (the weight itself is per material)
RP_FLOOR = 2
RP_COLLISIONS = 3
RP_ACTUATED = 4
RP_AMPLITUDE = 5
RP_PERIOD = 6
RP_BASE = 7
RP_START = 8  # s, actuation switch-on (T = base before it)
RP_CONTRACT_ONLY = 9
RP_VOXEL_SIZE = 10
RP_ENERGY_CHECK = 11  # 1 if the scene has no energy source but gravity (State.robot_budget starts from it)
RP_WEIGHT = 12  # N, total weight (0 without gravity)
RP_E_FLOOR = 13  # J, absolute slack of the energy budget (1e-9 of sum E s^3)
RP_REBUILD_DRIFT = 14  # m, candidate lists are rebuilt after this drift (0: every step)
RP_CLOCK0 = 15  # s, zero of the actuation clock: 0 (absolute, VoxCAD) or RP_START (from-start clock)
RP_MAX_LEN = 16  # cap on the length factor 1 + cte T (Actuation.max_length_factor; 0: no cap)
RP_DRAG = 17  # kg/m^3, quadratic drag coefficient of the surrounding fluid (Scene.drag; 0: none)
RP_CVXS_FRICTION = 18  # 1 if the robot's floor uses the CVXS friction rule (Scene.friction "cvxs")
RP_COLS = 19

# Per-robot energy budget `robot_budget` (n_robots, RB_COLS) of the State: set when a run starts and
# switched off by an outside source of energy (Simulation.set_motion during a run, set_force).
RB_CHECK = 0  # 1 while the run has no energy source but gravity: KE must stay in budget
RB_KE0 = 1  # J, kinetic energy at step 0
RB_Z0 = 2  # m, COM height at step 0
RB_COLS = 3

# Per-robot index ranges `robot_range` (n_robots, RR_COLS), half-open.
RR_V0, RR_V1, RR_L0, RR_L1, RR_S0, RR_S1 = 0, 1, 2, 3, 4, 5  # voxels, links, surface voxels
RR_COLS = 6

# Feature bits of a scene (Model.features). The drivers compile one specialisation per set of bits
# (Numba literal dispatch), so code for a feature the scene lacks is not in its kernels at all.
F_GRAVITY = 1  # gravity term
F_FLOOR = 2  # floor contact and friction
F_COLLIDE = 4  # self-collision (collisions on and surface voxels present)
F_THERMAL = 8  # actuation: temperature update, thermal rest lengths and contact sizes
F_FIXED = 16  # fixed degrees of freedom / prescribed poses: the constraint pass
F_LOADS = 32  # external forces or moments
F_MULTI = 64  # more than one material: per-element material lookups
F_POISSON = 128  # volume effects: Poisson stress and transverse areas (section 11.3), the transverse pass
F_NONLINEAR = 256  # nonlinear stress-strain curves with plastic unloading (section 12)
F_DRAG = 512  # fluid drag on the exposed faces (Scene.drag; evosoro _voxcad_land_water's FluidEnvironment)
# the floor friction rule of the VoxCAD-era CVXS_Voxel (Scene.friction "cvxs"; evosoro's engines)
F_CVXS_FRICTION = 1024
# the self-contact of the VoxCAD-era CVXS_BondCollision (Scene.collision_model "cvxs"; evosoro's engines)
F_CVXS_CONTACT = 2048
# axial strain over the nominal voxel size (Scene.bond_strain "cvxs", CVXS_BondInternal; with actuation)
F_CVXS_STRAIN = 4096
# the small/large-angle switch of CVXS_BondInternal (Scene.bond_mode "cvxs")
F_CVXS_BOND_MODE = 8192
F_ALL = 16383
FEATURE_NAMES = {F_GRAVITY: "gravity", F_FLOOR: "floor", F_COLLIDE: "collisions", F_THERMAL: "actuation",
                 F_FIXED: "fixed", F_LOADS: "loads", F_MULTI: "materials", F_POISSON: "poisson",
                 F_NONLINEAR: "nonlinear", F_DRAG: "drag", F_CVXS_FRICTION: "cvxs_friction",
                 F_CVXS_CONTACT: "cvxs_contact", F_CVXS_STRAIN: "cvxs_strain",
                 F_CVXS_BOND_MODE: "cvxs_bond_mode"}
F_WIDE_LINKS = F_POISSON | F_NONLINEAR  # features that need the LS_COLS_FULL link state
# bits each pass of a step reads (the rest do not change its code)
F_LINK_PASS = F_THERMAL | F_MULTI | F_POISSON | F_NONLINEAR | F_CVXS_STRAIN | F_CVXS_BOND_MODE
F_CONTACT_PASS = F_THERMAL | F_MULTI | F_CVXS_CONTACT
# the voxel pass, and the corner and transverse passes and the step loop that take its bits
F_VOXEL_PASS = (F_GRAVITY | F_FLOOR | F_COLLIDE | F_THERMAL | F_FIXED | F_LOADS | F_MULTI | F_POISSON | F_DRAG
                | F_CVXS_FRICTION)
