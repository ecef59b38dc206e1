//! The input-validation error every crate's validators return: the rule a value breaks,
//! with the field it came from.

/// A value that breaks a rule. `field` is the dotted name of what was checked (for
/// example `sensor.exposure` or `model.widths`); the message names it too, and says the
/// value and the rule.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct Invalid {
    /// What was checked, dotted (`sensor.exposure`, `lights[2]`).
    pub field: String,
    /// The whole message, for a person.
    pub message: String,
}

impl Invalid {
    /// `field` breaks a rule; `message` says which.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self { field: field.into(), message: message.into() }
    }

    /// The same error, found inside `outer` (prefixes the field and the message).
    pub fn within(self, outer: &str) -> Self {
        Self { field: format!("{outer}.{}", self.field), message: format!("{outer}: {}", self.message) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_prefixes_field_and_message() {
        let e = Invalid::new("exposure", "exposure must be positive, got 0").within("sensor");
        assert_eq!(e.field, "sensor.exposure");
        assert_eq!(e.to_string(), "sensor: exposure must be positive, got 0");
    }
}
