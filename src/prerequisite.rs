//! What a test does when something it needs from the machine is missing (LPIPS weights, a GPU
//! adapter, Xvfb): outside CI it prints why and skips; in CI, where `.ci/run` installs those
//! things and sets `NERFGRASP_CI`, a missing one is a failure, so CI cannot go green without
//! running the tests that need it.

/// The variable `.ci/run` sets.
pub const CI_VARIABLE: &str = "NERFGRASP_CI";

/// Whether missing prerequisites are failures here (`NERFGRASP_CI` set and not `0`).
pub fn required() -> bool {
    std::env::var_os(CI_VARIABLE).is_some_and(|v| v != "0" && !v.is_empty())
}

/// `test` cannot run because `why`: panics under CI, otherwise prints the reason so the caller
/// can return.
pub fn missing(test: &str, why: &str) {
    if required() {
        panic!("{test}: {why}, and {CI_VARIABLE} is set, so this is a failure, not a skip");
    }
    println!("{test}: skipped, {why}");
    eprintln!("{test}: skipped, {why}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_prerequisite_fails_exactly_when_ci_requires_it() {
        let outcome = std::panic::catch_unwind(|| missing("probe", "nothing"));
        assert_eq!(outcome.is_err(), required());
    }
}
