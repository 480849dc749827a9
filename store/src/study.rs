//! The study row and the questionnaire, frozen by `telestudy init`.

use sqlx::Row;

use crate::{rfc3339, Result, Store, StoreError};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StudyKind {
    /// A real study.
    Study,
    /// The simulated study of `telestudy demo`.
    Demo,
}

impl StudyKind {
    pub fn name(self) -> &'static str {
        match self {
            StudyKind::Study => "study",
            StudyKind::Demo => "demo",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Polarity {
    /// Agreeing is good (e.g. "I felt in control").
    Positive,
    /// Agreeing is bad (e.g. "I felt frustrated").
    Negative,
}

impl Polarity {
    pub fn name(self) -> &'static str {
        match self {
            Polarity::Positive => "positive",
            Polarity::Negative => "negative",
        }
    }

    pub fn parse(s: &str) -> Option<Polarity> {
        match s {
            "positive" => Some(Polarity::Positive),
            "negative" => Some(Polarity::Negative),
            _ => None,
        }
    }
}

/// One questionnaire item.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LikertItem {
    /// Short stable key, e.g. `q1`.
    pub item: String,
    pub text: String,
    pub polarity: Polarity,
    /// Points of the scale (7: strongly disagree … strongly agree).
    pub points: u8,
}

/// What `telestudy init` freezes.
#[derive(Debug, Clone, PartialEq)]
pub struct NewStudy {
    pub name: String,
    pub kind: StudyKind,
    pub seed: u64,
    pub protocol_toml: String,
    /// The parsed protocol, canonical: what two `init`s are compared by.
    pub protocol_json: String,
    pub items: Vec<LikertItem>,
    pub created_utime: i64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct StudyRow {
    pub name: String,
    pub kind: StudyKind,
    pub created_at: String,
    pub seed: u64,
    pub protocol_toml: String,
    pub protocol_json: String,
}

impl Store {
    /// The study, if `init` has run.
    pub fn study(&self) -> Result<Option<StudyRow>> {
        let row = self.block_on(
            sqlx::query(
                "SELECT name, kind, created_at, seed, protocol_toml, protocol_json FROM study",
            )
            .fetch_optional(&self.pool),
        )?;
        row.map(|r| {
            let kind = match r.get::<String, _>("kind").as_str() {
                "demo" => StudyKind::Demo,
                "study" => StudyKind::Study,
                other => return Err(StoreError::Corrupt(format!("study kind {other:?}"))),
            };
            Ok(StudyRow {
                name: r.get("name"),
                kind,
                created_at: r.get("created_at"),
                seed: r.get::<i64, _>("seed") as u64,
                protocol_toml: r.get("protocol_toml"),
                protocol_json: r.get("protocol_json"),
            })
        })
        .transpose()
    }

    /// Freezes the study's protocol and questionnaire. A second `init` with the same protocol
    /// is a no-op (`false`); with another one it is refused: a study never changes protocol
    /// silently.
    pub fn init_study(&self, s: &NewStudy) -> Result<bool> {
        if let Some(existing) = self.study()? {
            if existing.protocol_json == s.protocol_json && existing.kind == s.kind {
                return Ok(false);
            }
            return Err(StoreError::refused(format!(
                "{} already holds the {} \"{}\" (created {}) with another protocol; a study's \
                 protocol never changes: use another --db for a new study",
                self.path.display(),
                existing.kind.name(),
                existing.name,
                existing.created_at
            )));
        }
        self.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
            sqlx::query(
                "INSERT INTO study (id, name, kind, created_at, seed, protocol_toml, protocol_json) \
                 VALUES (1, ?, ?, ?, ?, ?, ?)",
            )
            .bind(&s.name)
            .bind(s.kind.name())
            .bind(rfc3339(s.created_utime))
            .bind(s.seed as i64)
            .bind(&s.protocol_toml)
            .bind(&s.protocol_json)
            .execute(&mut *tx)
            .await?;
            for (i, item) in s.items.iter().enumerate() {
                sqlx::query(
                    "INSERT INTO likert_items (item, idx, text, polarity, points) VALUES (?, ?, ?, ?, ?)",
                )
                .bind(&item.item)
                .bind(i as i64 + 1)
                .bind(&item.text)
                .bind(item.polarity.name())
                .bind(i64::from(item.points))
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await
        })?;
        Ok(true)
    }

    /// The questionnaire, in order.
    pub fn likert_items(&self) -> Result<Vec<LikertItem>> {
        let rows = self.block_on(
            sqlx::query("SELECT item, text, polarity, points FROM likert_items ORDER BY idx")
                .fetch_all(&self.pool),
        )?;
        rows.into_iter()
            .map(|r| {
                let p: String = r.get("polarity");
                Ok(LikertItem {
                    item: r.get("item"),
                    text: r.get("text"),
                    polarity: Polarity::parse(&p)
                        .ok_or_else(|| StoreError::Corrupt(format!("polarity {p:?}")))?,
                    points: u8::try_from(r.get::<i64, _>("points"))
                        .map_err(|_| StoreError::Corrupt("likert points".into()))?,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::fresh;

    pub fn study(json: &str) -> NewStudy {
        NewStudy {
            name: "t".into(),
            kind: StudyKind::Study,
            seed: 1,
            protocol_toml: "x".into(),
            protocol_json: json.into(),
            items: vec![LikertItem {
                item: "q1".into(),
                text: "I felt in control.".into(),
                polarity: Polarity::Positive,
                points: 7,
            }],
            created_utime: 0,
        }
    }

    #[test]
    fn the_protocol_is_frozen() {
        let (_d, s) = fresh();
        assert!(s.study().unwrap().is_none());
        assert!(s.init_study(&study("{}")).unwrap());
        assert!(!s.init_study(&study("{}")).unwrap(), "same protocol: no-op");
        let e = s
            .init_study(&study("{\"other\":1}"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("never changes"), "{e}");
        assert_eq!(s.study().unwrap().unwrap().protocol_json, "{}");
        assert_eq!(s.likert_items().unwrap().len(), 1);
    }
}
