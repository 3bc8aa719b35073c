//! Technician PIN: an Argon2id hash in PHC string form in the configuration,
//! checked when a technician logs in on the console.

use argon2::password_hash::phc::PasswordHash;
use argon2::password_hash::{PasswordHasher, PasswordVerifier};
use argon2::Argon2;

/// A configured PIN hash is not a usable Argon2 PHC string.
#[derive(Debug, thiserror::Error)]
#[error("not an Argon2 PHC string (make one with `pickcell console hash-pin`): {0}")]
pub struct BadHash(String);

/// Checks that `hash` is an Argon2 hash that [`verify`] can use.
pub fn check_hash(hash: &str) -> Result<(), BadHash> {
    let parsed = PasswordHash::new(hash).map_err(|err| BadHash(err.to_string()))?;
    if !parsed.algorithm.as_str().starts_with("argon2") {
        return Err(BadHash(format!("algorithm {}", parsed.algorithm)));
    }
    Ok(())
}

/// A proposed PIN is not 4 to 12 digits.
#[derive(Debug, thiserror::Error)]
#[error("a PIN is 4 to 12 digits (0-9)")]
pub struct BadPin;

/// Checks that `pin` is usable as a technician PIN: 4 to 12 digits, so that
/// it can be typed on any terminal.
pub fn check_pin(pin: &str) -> Result<(), BadPin> {
    if (4..=12).contains(&pin.len()) && pin.bytes().all(|b| b.is_ascii_digit()) {
        Ok(())
    } else {
        Err(BadPin)
    }
}

/// Hashes `pin` with a fresh random salt.
pub fn hash_pin(pin: &str) -> String {
    Argon2::default()
        .hash_password(pin.as_bytes())
        .expect("Argon2 with default parameters hashes any input")
        .to_string()
}

/// Whether `pin` matches `hash`. A malformed hash matches nothing.
pub fn verify(pin: &str, hash: &str) -> bool {
    PasswordHash::new(hash).is_ok_and(|parsed| {
        Argon2::default()
            .verify_password(pin.as_bytes(), &parsed)
            .is_ok()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hashed_pin_verifies_and_another_does_not() {
        let hash = hash_pin("2468");
        check_hash(&hash).unwrap();
        assert!(verify("2468", &hash));
        assert!(!verify("2469", &hash));
    }

    #[test]
    fn pins_are_four_to_twelve_digits() {
        check_pin("2468").unwrap();
        check_pin("012345678901").unwrap();
        assert!(check_pin("246").is_err());
        assert!(check_pin("24a8").is_err());
        assert!(check_pin("0123456789012").is_err());
    }

    #[test]
    fn malformed_hashes_are_refused() {
        assert!(check_hash("2468").is_err());
        assert!(check_hash("").is_err());
        assert!(!verify("2468", "2468"));
    }
}
