//! What a benchmark ran on, printed with every `bench` line: figures from another machine are
//! only compared through ratios measured in the same run.

use serde::Serialize;

use crate::field::cpu::Isa;

/// The machine a benchmark ran on.
#[derive(Clone, Debug, Serialize)]
pub struct Machine {
    /// The CPU's model name (`/proc/cpuinfo`), or the architecture where that is not readable.
    pub cpu: String,
    /// The instruction set the decoder kernel runs with on it.
    pub kernel: String,
    /// Threads the parallel work ran on.
    pub threads: usize,
}

impl Machine {
    /// Read the CPU's model name, the kernel's instruction set and the thread count here.
    pub fn detect() -> Self {
        Machine {
            cpu: cpu_model().unwrap_or_else(|| std::env::consts::ARCH.to_string()),
            kernel: format!("{:?}", Isa::detect()),
            threads: rayon::current_num_threads(),
        }
    }
}

/// The first `model name` of `/proc/cpuinfo`, with its family and model numbers (AMD's "AMD
/// EPYC" alone does not say which generation).
fn cpu_model() -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let name = field("model name")?;
    Some(match (field("cpu family"), field("model")) {
        (Some(family), Some(model)) => format!("{name} (family {family}, model {model})"),
        _ => name,
    })
}
