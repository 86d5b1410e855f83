//! A panic in a service ends the process at once.
//!
//! Without this, a panic unwinds first: every destructor on the way up runs, the iceoryx2
//! node removes its files, and only then does the process exit, so the launcher's watchdog
//! (and through it the actuator's gate) sees the death tens of milliseconds later than a
//! SIGKILL. A service has no use for the unwinding: the launcher restarts it from scratch,
//! and the dead node's files are removed by the next node's dead-node cleanup, exactly as
//! after a SIGKILL.
//!
//! [`abort_on_panic`] (called by [`crate::run_service`] for every service binary) installs a
//! panic hook that
//!
//! 1. logs the panic at ERROR with the service, the message and the source location;
//! 2. runs the thread's last words, if the service set some with [`set_last_words`] (the
//!    actuator puts the drive in neutral and publishes a `stopping` state there, so the
//!    chair stops at the panic rather than at the drive link's timeout);
//! 3. aborts the process (SIGABRT), before any unwinding.
//!
//! Library code and tests never install the hook: a panic in a test (or inside the fuzz
//! harness's `catch_unwind`) unwinds as usual.

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, Ordering};

thread_local! {
    static LAST_WORDS: RefCell<Option<Box<dyn FnMut()>>> = const { RefCell::new(None) };
}

/// Set while the hook runs: a panic inside the last words must not run them again.
static IN_HOOK: AtomicBool = AtomicBool::new(false);

/// What a panic payload says: the message of `panic!("...")` (a `&str` or a `String`);
/// for a payload of any other type (`std::panic::panic_any`), which carries no text, the
/// fixed words "(a panic payload that is not a string)".
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&'static str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.as_str()
    } else {
        "(a panic payload that is not a string)"
    }
}

/// Installs the abort-on-panic hook for `service` (see the module docs). Call it once, at
/// the start of the binary's `main`, after tracing is set up.
pub fn abort_on_panic(service: &str) {
    let service = service.to_owned();
    std::panic::set_hook(Box::new(move |info| {
        let location = info
            .location()
            .map_or_else(|| "unknown".to_owned(), |l| l.to_string());
        tracing::error!(
            service = %service,
            location = %location,
            "panic: {}; ending the process at once (abort)",
            panic_message(info.payload())
        );
        if !IN_HOOK.swap(true, Ordering::SeqCst) {
            run_last_words();
        }
        std::process::abort();
    }));
}

/// Sets what this thread does when it panics, right before the process aborts: put the
/// hardware in a safe state, tell the others. It runs inside the panic hook, so it must
/// not rely on anything the panicking code may have left half-changed: take shared state
/// with `try_borrow_mut` and give up when it is busy. Replaces any earlier last words of
/// the thread.
pub fn set_last_words(f: impl FnMut() + 'static) {
    LAST_WORDS.with(|lw| {
        if let Ok(mut slot) = lw.try_borrow_mut() {
            *slot = Some(Box::new(f));
        }
    });
}

/// Forgets this thread's last words (before the state they use goes away).
pub fn clear_last_words() {
    LAST_WORDS.with(|lw| {
        if let Ok(mut slot) = lw.try_borrow_mut() {
            *slot = None;
        }
    });
}

/// Runs this thread's last words once, if any; returns whether there were some. The panic
/// hook calls it; it is public so a test can check a service's last words without a panic.
pub fn run_last_words() -> bool {
    LAST_WORDS
        .try_with(|lw| match lw.try_borrow_mut() {
            Ok(mut slot) => match slot.take() {
                Some(mut f) => {
                    f();
                    true
                }
                None => false,
            },
            Err(_) => false,
        })
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::rc::Rc;

    #[test]
    fn last_words_run_once_and_can_be_cleared() {
        let count = Rc::new(std::cell::Cell::new(0));
        let c = Rc::clone(&count);
        set_last_words(move || c.set(c.get() + 1));
        assert!(run_last_words());
        assert!(!run_last_words(), "they ran already");
        assert_eq!(count.get(), 1);
        let c = Rc::clone(&count);
        set_last_words(move || c.set(c.get() + 10));
        clear_last_words();
        assert!(!run_last_words());
        assert_eq!(count.get(), 1);
    }

    #[test]
    fn the_message_of_both_payload_kinds() {
        let s: Box<dyn std::any::Any + Send> = Box::new("static text");
        assert_eq!(panic_message(s.as_ref()), "static text");
        let s: Box<dyn std::any::Any + Send> = Box::new(format!("value {}", 3));
        assert_eq!(panic_message(s.as_ref()), "value 3");
        let s: Box<dyn std::any::Any + Send> = Box::new(7_u8);
        assert!(panic_message(s.as_ref()).contains("not a string"));
    }
}
