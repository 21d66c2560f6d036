//! Two pieces of work on two threads: a field laptop has two cores or more (on one it still
//! works, without the gain), and the solver's heaviest loop, the joint fit's search for the
//! cores' lag, has two independent halves (the x and the z baseline). Each half computes what
//! it would alone, so the results are the same bits as one after the other.

/// `a()` on this thread and `b()` on another, both results; a panic in either is this
/// thread's.
pub fn join<A: Send, B: Send>(
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    std::thread::scope(|scope| {
        let other = scope.spawn(b);
        let first = a();
        let second = other
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (first, second)
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn both_halves_run_and_come_back_in_order() {
        let here = std::thread::current().id();
        let (a, b) = super::join(
            || (std::thread::current().id(), 1 + 1),
            || (std::thread::current().id(), "two"),
        );
        assert_eq!((a.0, a.1, b.1), (here, 2, "two"));
        assert_ne!(b.0, here);
    }

    #[test]
    #[should_panic(expected = "the other half")]
    fn a_panic_on_the_other_thread_is_this_threads() {
        super::join(|| 1, || panic!("the other half"));
    }
}
