//! `glance plan SCENE [--json] [--svg FILE] [--exhaustive [--exhaustive-limit N]] [--budget-ms N] [--threads N]`:
//! plan from a scene file and print the plan (text or JSON).

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use glance_planner::scene::Scene;
use glance_planner::{plan, plan_minimal, PlannerOptions};

/// Arguments of `glance plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The scene file (TOML; see `host/scenes/`).
    pub scene: PathBuf,
    /// Print the plan as JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also draw the plan on the top view (SVG), as in the paper's Fig. 11.
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Turn pruning off (verification; slow on large scenes).
    #[arg(long)]
    pub exhaustive: bool,
    /// Largest estimated number of observations `--exhaustive` evaluates
    /// before refusing (default 5e7, a few minutes).
    #[arg(long)]
    pub exhaustive_limit: Option<f64>,
    /// Anytime budget in milliseconds: return the incumbent when it runs out.
    #[arg(long)]
    pub budget_ms: Option<u64>,
    /// Use the planner's own simple visibility/disambiguation predicate
    /// instead of the full models.
    #[arg(long)]
    pub minimal_models: bool,
    /// Slices of the undecided band of eq. 5.
    #[arg(long, default_value_t = 3)]
    pub undecided_nodes: usize,
    /// Threads of the branch and bound (0, the default: every core; the
    /// plan is the same for every value).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Run `glance plan`.
pub fn run(args: PlanArgs) -> Result<(), String> {
    let text = std::fs::read_to_string(&args.scene)
        .map_err(|e| format!("cannot read {}: {e}", args.scene.display()))?;
    let scene = Scene::from_toml_str(&text).map_err(|e| e.to_string())?;
    let problem = scene
        .problem()
        .map_err(|e| format!("{}: {e}", args.scene.display()))?;
    let mut options = PlannerOptions::default();
    options.exhaustive = args.exhaustive;
    options.budget = args.budget_ms.map(Duration::from_millis);
    options.undecided_nodes = args.undecided_nodes;
    options.threads = args.threads;
    if args.exhaustive {
        let limit = args
            .exhaustive_limit
            .unwrap_or(glance_planner::EXHAUSTIVE_LIMIT);
        let work = glance_planner::exhaustive_estimate(&problem, &options);
        if work > limit {
            return Err(format!(
                "{}: exhaustive search would evaluate about {work:.1e} observations (about {:.0} s at 5 µs each), above the limit of {limit:.1e}; raise it with --exhaustive-limit {:.0e} or plan with fewer max_observations",
                args.scene.display(),
                work * 5e-6,
                work * 1.1
            ));
        }
    }
    let p = if args.minimal_models {
        plan_minimal(&problem, &options)
    } else {
        plan(&problem, &options)
    };
    if args.json {
        println!("{}", p.to_json());
    } else {
        print!("scene {}\n{}", scene.name, p.to_text());
    }
    if let Some(out) = &args.svg {
        glance_eval::figures::plan_svg::write(&problem, &p, out)?;
        if !args.json {
            println!("wrote {}", out.display());
        }
    }
    Ok(())
}
