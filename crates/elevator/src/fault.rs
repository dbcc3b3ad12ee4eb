//! Faults the simulated bank injects on request (tests, `storey elevator serve --fault`,
//! `POST /sim/faults`), and their text form.

/// A fault the simulated bank injects on request.
#[derive(Clone, Debug, PartialEq)]
pub enum Fault {
    /// Every connection is dropped without a close frame.
    DropConnections,
    /// The next reply (ack and result) to any request is never sent.
    SwallowNextReply,
    /// The next destination call is cancelled with `no_lifts_available`.
    CancelNextCall,
    /// A car goes out of service (`lift_mode` -1, `fault_active`); its calls are
    /// cancelled with `cannot_serve_now`.
    OutOfService {
        /// The lift (index into the layout).
        lift: usize,
    },
    /// A car comes back into service.
    BackInService {
        /// The lift.
        lift: usize,
    },
    /// A person stands in the doorway of a car for `seconds` from the next time its doors
    /// open (at once if they are open).
    DoorHeld {
        /// The lift.
        lift: usize,
        /// How long (s).
        seconds: f64,
    },
    /// The car skips its next stop.
    SkipFloor {
        /// The lift.
        lift: usize,
    },
    /// Every token expires now (the server closes their sockets with 4401).
    ExpireTokens,
}

/// Reads a fault as the CLI and the test endpoint write it: `KIND[:LIFT[:SECONDS]][@T]`,
/// lifts numbered from 1 in layout order, `T` the bank time (s) it strikes at (0 = now):
/// `drop`, `no-reply`, `cancel`, `out-of-service:L`, `in-service:L`, `door-held:L:S`,
/// `skip-floor:L`, `expire-token`.
pub fn parse_fault(spec: &str) -> Result<(f64, Fault), String> {
    let (body, at) = match spec.split_once('@') {
        Some((b, t)) => (
            b,
            t.parse::<f64>()
                .ok()
                .filter(|t| t.is_finite() && *t >= 0.0)
                .ok_or(format!("bad time `{t}` in `{spec}`"))?,
        ),
        None => (spec, 0.0),
    };
    let mut parts = body.split(':');
    let kind = parts.next().unwrap_or_default();
    let lift = |p: Option<&str>| -> Result<usize, String> {
        p.and_then(|x| x.parse::<usize>().ok())
            .filter(|&l| l >= 1)
            .map(|l| l - 1)
            .ok_or(format!("`{spec}`: expected a lift number from 1"))
    };
    let fault = match kind {
        "drop" => Fault::DropConnections,
        "no-reply" => Fault::SwallowNextReply,
        "cancel" => Fault::CancelNextCall,
        "out-of-service" => Fault::OutOfService { lift: lift(parts.next())? },
        "in-service" => Fault::BackInService { lift: lift(parts.next())? },
        "door-held" => {
            let l = lift(parts.next())?;
            let s = parts.next().and_then(|s| s.parse::<f64>().ok()).filter(|s| s.is_finite() && *s > 0.0);
            Fault::DoorHeld { lift: l, seconds: s.ok_or(format!("`{spec}`: expected door-held:LIFT:SECONDS"))? }
        }
        "skip-floor" => Fault::SkipFloor { lift: lift(parts.next())? },
        "expire-token" => Fault::ExpireTokens,
        other => {
            return Err(format!(
                "unknown fault `{other}` (drop, no-reply, cancel, out-of-service:L, in-service:L, door-held:L:S, skip-floor:L, expire-token)"
            ));
        }
    };
    if parts.next().is_some() {
        return Err(format!("`{spec}`: too many fields"));
    }
    Ok((at, fault))
}
