//! Error messages for people: an error and its chain of sources in one
//! line, each cause said once.

/// `error: source: source's source…`, skipping a cause whose text its
/// parent's message already contains (library errors that print their
/// source *and* expose it, like `"{path}: {source}"`, would otherwise say
/// it twice).
pub fn error_report(e: &(dyn std::error::Error + 'static)) -> String {
    let mut parts: Vec<String> = vec![e.to_string()];
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !parts.last().is_some_and(|p| p.contains(&text)) {
            parts.push(text);
        }
        cause = c.source();
    }
    parts.join(": ")
}

/// [`error_report`] as a method of every error (`e.report()`), for tests
/// and front ends that check or show the whole chain.
pub trait ErrorReport {
    /// The error and its sources, joined by `": "`.
    fn report(&self) -> String;
}

impl<E: std::error::Error + 'static> ErrorReport for E {
    fn report(&self) -> String {
        error_report(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Wrapped {
        text: String,
        source: Option<std::io::Error>,
    }
    impl std::fmt::Display for Wrapped {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(&self.text)
        }
    }
    impl std::error::Error for Wrapped {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            self.source.as_ref().map(|e| e as _)
        }
    }

    #[test]
    fn each_cause_is_said_once() {
        let io = || std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let said_twice = Wrapped {
            text: "model.unif: no such file".into(),
            source: Some(io()),
        };
        assert_eq!(error_report(&said_twice), "model.unif: no such file");
        let said_once = Wrapped {
            text: "reading model.unif".into(),
            source: Some(io()),
        };
        assert_eq!(error_report(&said_once), "reading model.unif: no such file");
    }
}
