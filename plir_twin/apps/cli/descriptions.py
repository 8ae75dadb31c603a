"""What each command does, in full: its ``--help`` description and its section of docs/commands.md.

One paragraph per command (Markdown: backticks name options, files and JSON keys). The parser attaches them
(:func:`plir_twin.apps.cli.parser.build_parser`), so ``plir COMMAND --help`` and the generated reference say the same.
"""

DESCRIPTIONS = {
    'model info': (
        "Joints, actuators, masses, limits, supply voltage; the text's columns carry their units, `--json` has every actuator constant."
    ),
    'model export': (
        'A self-contained robot and scene MJCF for any parameter set (an overlay, or `identified.toml` from `plir identify`), with its `overlay.toml`'
        ' and parameter table; the files compile to exactly the model the package builds.'
    ),
    'ik': (
        'Damped least squares IK of the detached gripper centre; JSON has `theta` (5 angles, rad: line rotation then theta1..theta4) and '
        '`residual_m`.'
    ),
    'solve': (
        'IK of the waypoints, quintic (or cubic) B-spline, ID model at 15 ms, time scaling to the torque/speed/current limits, charge J (eq. 2.33); '
        "JSON `clearance` (`commanded`: `distance_m`, `time_s`, `part`, `obstacle`, and `line`; the robot's minimum distance from the obstacle boxes,"
        ' negative for penetration, null without obstacles); `--out` writes `record.npz`, `summary.json`, `command.csv` (the 15 ms joint-angle '
        'command).'
    ),
    'simulate': (
        'Closed-loop rollout on the full twin (discrete PID of Tables A.3/A.4, prefilter, dcmotors, friction, backlash, passive line rotation) with '
        'the 1 s / 2 s lab holds (0..60 s each); JSON as `plir solve` plus `tracking_rmse_rad` and `clearance.simulated`; `limit_ratio` and the J^P '
        "penalties come from the rollout's own torque, speed and currents (`--limits simulated`, the default) or, as the dissertation's application "
        "penalised its Simulink ITO (Sections 5.1.2.3-5.1.2.5), from the ID model's check of the command (`--limits command`; the charge stays the "
        "closed loop's, and `simulated_limit_ratio` keeps the rollout's own; also on `plir optimise` and `plir landscape` with `--model full`); "
        '`--log` writes a lab log; instability (any MuJoCo divergence warning, a non-finite state, a link more than 3 rad outside its commanded '
        'range, a current beyond 5x the stall current) exits 2.'
    ),
    'optimise': (
        'Nelder-Mead over the interval times (Chapter 4): TRO (ratios, time-scaled, cost J) or ITO (interval times, cost J^P), with `[avoidance] '
        'clearance` as a constraint on the commanded (and with `full` the simulated) path and the guardrails of `plir_twin/optimise/guard.py` (an '
        'infeasible start replaced by the time-scaled baseline or slower, the result the best feasible point evaluated); JSON as `plir solve` plus '
        '`optimiser` (`method`, `success`, `reason`, `start_cost_C`, `cost_C`, `start`, `evaluations`, `iterations`, `baseline_charge_C`, `trace`); '
        'exits 3 with `reason` on stderr whenever `success` is false (a limit broken, the clearance not kept, a bound the cost still falls towards, '
        'no feasible start, no convergence). With `--method spacetime`: spatio-temporal optimisation (`plir_twin/optimise/spacetime.py`): the '
        "intermediate waypoints (each within +-`--box` per axis, default 10 cm, of the planner's or the scenario's, clipped to the admissible region "
        'x <= 0, y >= 0, reachable by IK) and the interval times (0.3..2 s) with CMA-ES (the `cma` package, bounds by its BoundTransform; initial '
        'steps 1 cm and 0.05 s; `--restarts` from the best point with the population doubled, default 2, within `--generations`, default 120), a '
        'whole generation per `mujoco.batch` (on the ID model in `--workers` forked processes, default the idle cores: the same result with any '
        "number); cost J^P plus the same clearance constraint and guardrails as ITO, started from guarded ITO's result (`--start ito`, default) or "
        "the scenario's waypoints and times; seeded (`--seed`, same seed same output), progress bar with the best cost so far; JSON as `plir "
        'optimise` with the optimised `waypoints` and `optimiser.start_waypoints`, `generations`, `population`, `history` (per generation), `ito` '
        "(the ITO run it started from); exit 2 for a box with no admissible point, a clearance the first or last waypoint's pose already breaks, a "
        'population below 4; exit 3 whenever `success` is false (as ITO, and when the generation budget ran out before the search stalled or '
        'converged). `--robust N --dist FILE [--robust-quantile Q] [--seed S]` (with `--method ito` or `spacetime` and `--model full`) optimises the '
        'mean (or quantile) of J^P over N fixed samples with the clearance required on every one (a point where any sample collides, goes unstable or'
        " comes closer than the clearance is not feasible; spacetime steps each generation's commands with their samples in one batch). "
        "`--objective {window,settled}` (with `--model full`; refused on the ID model, which has no lag, and with `--online`) says what the "
        "closed-loop optimiser minimises: `window` (the default) J (eq. 2.33; J^P of eq. 4.3 for ITO and spacetime) over the command's window, "
        "`settled` the settled charge (`plir_twin/sim/settle.py`: J until the gripper is within 5 mm of the final waypoint and the current has "
        "fallen to the holding current) with J^P's limit penalties, per perturbed twin with `--robust`; `optimiser` gives `objective`, "
        "`settled_charge_C`, `lag_m` and the baseline's `baseline_settled_charge_C`, `baseline_lag_m`. Whatever the objective, a closed-loop "
        "result whose gripper is more than 10 mm from the final waypoint at the end of the command's window (`lag_m`, `LAG_TOL_M`) is not "
        "successful (exit 3). "
        "`--online` runs Section 4.3.3's test instead (`plir_twin/optimise/online.py`): per pass the plan (an `[instance]` scenario planned "
        "automatically round its class's boxes; given waypoints whose time-scaled baseline breaks the clearance moved to the nearest that keep "
        "it, by the feasible reference's push along the clearance's gradient: `push` in the JSON), guarded ITO on the on-board objective "
        "(`plir_twin/optimise/onboard.py`), the keep-or-baseline "
        "decision from on-board numbers only, then the baseline and the result measured on the closed loop; prints `plan_s`, `optimise_s`, "
        "`verify_s`, `computing_charge_C` (I_C x the on-board CPU time), the settled charge saved, `pays` (computing <= 0.1 x saving; the share "
        "with the measuring rollouts counted beside it) and what was kept; JSON `online`; exit 3 when a pass has no acceptable manoeuvre or "
        "the on-board decision proved wrong on the closed loop (a baseline kept because nothing paid is acceptable)."
    ),
    'ensemble': (
        'N perturbed closed-loop twins of one command (parameters drawn from a distribution file, `plir_twin/optimise/distribution.py`; '
        "`identified.toml` accepted; `models/uncertainty.toml` is the identification's) in `mujoco.batch`: charge mean and 5/50/95th percentiles, "
        "P(limit broken), P(collision), P(clearance below the scenario's), clearance, tracking and final-pose errors, a rank-correlation sensitivity "
        'ranking; unstable samples counted, never raised; `--out` writes `ensemble.json`, `samples.csv`, a fan chart of the currents, the gripper '
        'paths over the obstacles and the charge histogram.'
    ),
    'landscape': (
        'Enumerated cost landscape (Sections 4.1.1, 4.2.1): every finished point goes to `checkpoint.jsonl` as it arrives, so a killed sweep finishes'
        ' with `--resume` without recomputing; local worker processes or a Dask cluster (`--scheduler tcp://HOST:8786`, which needs the `[dask]` '
        "extra: `pip install 'plir-twin[dask]'`; on SLURM start one with `dask_jobqueue.SLURMCluster` and pass its `scheduler_address`). A 2-D "
        'landscape (ITO with two intervals, TRO with two ratios) also gets `landscape.png` beside its JSON, as Figures 4.6-4.10: contours of J^P (or '
        'J), the limit boundary, the grid minimum, and with `--trace` (a `plir optimise --json` output) the Nelder-Mead evaluations; other '
        'dimensions, and grids of one point on an axis, get no figure, and the output says so; `--sensors lab` (with `--model full`) costs every '
        "point with the lab's sensor model (seed 0, no dropped packets), as the dissertation's Simulink model had sensor noise and quantisation "
        '(Section 5.3.2).'
    ),
    'avoid': (
        'Obstacle avoidance: Lazy Theta* (and A* for comparison) on the 1 cm graph around the inflated boxes, the whole robot (MJCF collision geoms, '
        'FCL) checked against the boxes and the line on the commanded (and with `full` the simulated) path, re-planning with enlarged boxes while a '
        'path collides or comes closer than `[avoidance] clearance` (each manoeuvre\'s JSON has `clearance`, the top level `clearance_required_m`). '
        'Status `ok` only when every path keeps the clearance; a collision-free plan that never reaches it is `clearance not reached` (the best '
        'one, which `plir solve`/`simulate`/`optimise` still take), one that still collides `needs operator assistance`, and no path at all `no '
        'admissible path`: each exits 3 with its reason. `mode = "manual"` keeps the first and last waypoints, `mode = "automatic"` plans the '
        'front then the rear gripper.'
    ),
    'bench': (
        'Benchmarks (also `python benchmarks/bench.py`): rollout overhead, batch speed-up, ID vs closed loop, and spacetime on the ID model round the'
        " clamp with Section 4.3.3's online test (the computing charge I_C x its wall time against the charge it saves), with the defaults and beside"
        " them with an online budget (spacetime's SLSQP search: J 3.597 C in 167 evaluations, 0.74 s CPU, against the defaults' 3.565 C in 1426,"
        ' 4.2 s CPU, at a load of 3.7 on the shared 2-core machine).'
    ),
    'reproduce': (
        'Chapter 6 lab-test reproductions into `renders/NAME/`: videos, contact sheet, figures with commanded/simulated/actual curves, the actual lab'
        " log, `metrics.json`, `report.md` (both with each path's clearance, the ITO's `success`/`reason`, and the lab checks of the simulated run, "
        "of the simulated run with the lab's sensor model as the dissertation's Simulink had it, and of the actual one); the jumper's scene draws its"
        " pistol grip and the jumper cable its final waypoint reaches (the scenario's `[scene.jumper]`, Figure 6.13); exits 3 after writing them "
        'where an ITO was unsuccessful.'
    ),
    'render': (
        'Off-screen video of any saved record.'
    ),
    'view': (
        "Replays a record (or a scenario, solved and simulated on the closed loop first) in real time in MuJoCo's interactive viewer "
        "(`launch_passive`), the record's 15 ms frames set as `qpos` one by one, looping until the window is closed; it opens on the scene's fixed "
        "`side` camera (the line horizontal, the robot below it: MuJoCo's free camera keeps world z up, which is along the line here, so no "
        'azimuth/elevation shows it level; Esc frees the camera). Needs a display: without one, exit 2 and one line.'
    ),
    'identify': (
        "Fit any of the twin's parameters (`rear_arm.static_friction`, `core.backlash`, `mass.core`, ...) to lab logs by least squares on batched "
        'closed-loop rollouts of the logged commands, starting from the `--params` overlay (and `--base` over it), which the outputs record; solvers:'
        " `pattern` (the default, a batched compass search; robust where stick-slip makes the cost rough) or `least_squares` (scipy's trust-region "
        'reflective with the same soft-L1 cost and the batched Jacobian; exact where the cost is smooth, fewer rollouts for many parameters; measured'
        " comparison in `plir_twin/identify/fit.py`); JSON has `estimates`, `ci95` (never narrower than the solver's `resolution`: 1% of the start "
        'value for `pattern`, 0.1% for `least_squares`), `identifiable` (with the reason when not, e.g. static friction without a break-away segment '
        'in quantised or noisy logs), `warnings` (also one line each on stderr: `--sensors ideal` fitted to logs whose angles or currents lie on an '
        'ADC grid or are noisy), `residual_rms` per signal, `rollouts`, `wall_s`, `overlay`; writes `identified.toml` (an overlay for `--params`: the'
        ' estimates and the overlay it started from), fit figures and `report.md`. Static friction needs its own test: run '
        '`plir_twin.identify.manoeuvres.breakaway_test` under `breakaway_controller` (a soft loop) and identify its log with that controller as '
        '`--base` and `--replay-spikes 1`.'
    ),
    'library classes': (
        'The known obstacle classes (`plir_twin/data/classes/*.toml`: spacer, vibration damper, dead end, splice, suspension clamp, jumper pistol'
        " grip): each one's dimensions with their ranges, defaults and where the ranges come from, its boxes at the defaults, which grippers pass it"
        ' on which side, its clearance and inflation; a class that is not passable (the dead end) says what the robot does there. `--json` has the'
        ' same fields.'
    ),
    'library build': (
        "A manoeuvre library into `--out DIR` from a build spec (TOML: each class's grid per dimension, the grippers, the optimiser's budget, the "
        'robust step\'s samples and seed, the distribution, an optional parameter overlay; docs/manoeuvre-library.md): per class, grid point and gripper, the '
        'automatic planner, guarded ITO then spacetime on the closed loop, an ensemble over N perturbed twins and, where P(limit broken), '
        'P(collision) or P(clearance below) exceeds 0.05, the robust optimiser with its own held-out ensemble; an entry that still fails is stored '
        '`marked` with one mark per figure. Entries run on local processes (`--workers N`) or a Dask scheduler (`--scheduler ADDRESS`), '
        'checkpointed one by one (`--resume` computes only what is missing; the output counts `computed` and `reused`); the same spec gives the '
        'same entries whatever the workers. Writes `index.json`, `entries/<id>.npz` and `.json`, `figures/`; exits 3 after writing everything '
        'when an entry is marked or failed.'
    ),
    'library query': (
        "The library's manoeuvres for an obstacle instance (a scenario with `[instance]`: `class` and `dimensions`; `[[obstacle]]` boxes "
        "beside it are further hardware to clear), front then rear: the stored entry nearest in the class's normalised dimensions where both "
        'its commanded path (ID model) and its stored simulated path keep the clearance and no limit is broken; else the neighbours\' waypoints '
        'and times interpolated (inverse distance) and refined by a short guarded ITO on the ID model, its limits capped where the closed loop '
        "would reach them, then rolled out on the closed loop to check it (`verify_s`, not in `query_s`). `--json`: per pass `entry`, "
        '`distance`, `interpolated`, `refined`, both paths\' clearance, the limit ratios, J on the ID model and the closed loop, the stored '
        'ensemble figures; `query_s`, `computing_charge_C`. Refuses (exit 2) a library built for other parameters, an unknown class or a '
        'dimension outside its range; exits 3 where no answer keeps the clearance and the limits, or the nearest entry is marked.'
    ),
    'demo': (
        "The main job: the automatic clamp pass (front then rear) into `renders/demo/`; metrics.json and report.md carry each path's clearance and "
        "each ITO's `success`/`reason`; exits 3 after writing everything where an ITO was unsuccessful."
    ),
}
