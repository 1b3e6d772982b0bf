//! A recipe: the variables a client and the controller agreed on (by a setup request and its
//! reply), in order; data packages carry their values in that order, without names.

use crate::rtde::value::{Value, VarType};
use crate::rtde::{Reader, RtdeError};

/// An agreed list of variables.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recipe {
    /// The id the controller gave it (data packages start with it).
    pub id: u8,
    /// The variables and their types, in order.
    pub variables: Vec<(String, VarType)>,
}

impl Recipe {
    /// The recipe of a setup reply (`types`, one per requested name): a variable the
    /// controller does not have (`NOT_FOUND`) or that another client writes (`IN_USE`) is an
    /// error naming it, as is a reply of another length.
    pub fn from_setup(id: u8, names: &[String], types: &[String]) -> Result<Self, RtdeError> {
        if names.len() != types.len() {
            return Err(RtdeError::Refused(format!(
                "a recipe of {} variables: the controller answered {} types",
                names.len(),
                types.len()
            )));
        }
        let variables = names
            .iter()
            .zip(types)
            .map(|(n, t)| match t.as_str() {
                "NOT_FOUND" => Err(RtdeError::NotFound(n.clone())),
                "IN_USE" => Err(RtdeError::InUse(n.clone())),
                t => Ok((n.clone(), VarType::from_name(t)?)),
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { id, variables })
    }

    /// Bytes of one data package's values.
    pub fn size(&self) -> usize {
        self.variables.iter().map(|(_, t)| t.size()).sum()
    }

    /// Where `name` is in the recipe.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.variables.iter().position(|(n, _)| n == name)
    }

    /// Appends `values` (one per variable, of its type) to `out`; `out` is reused by callers
    /// on a periodic path, so nothing is allocated once it has grown to one package.
    pub fn encode_into(&self, values: &[Value], out: &mut Vec<u8>) -> Result<(), RtdeError> {
        if values.len() != self.variables.len() {
            return Err(RtdeError::Refused(format!(
                "{} values for a recipe of {} variables",
                values.len(),
                self.variables.len()
            )));
        }
        for ((name, t), v) in self.variables.iter().zip(values) {
            if v.var_type() != *t {
                return Err(RtdeError::WrongValue {
                    name: name.clone(),
                    got: v.var_type(),
                    expected: *t,
                });
            }
            v.write(out);
        }
        Ok(())
    }

    /// Decodes the values of a data package of recipe `recipe` into `out` (one per variable).
    pub fn decode_into(
        &self,
        recipe: u8,
        bytes: &[u8],
        out: &mut [Value],
    ) -> Result<(), RtdeError> {
        if recipe != self.id {
            return Err(RtdeError::WrongRecipe {
                got: recipe,
                expected: self.id,
            });
        }
        if out.len() != self.variables.len() {
            return Err(RtdeError::Refused(format!(
                "room for {} values, the recipe has {}",
                out.len(),
                self.variables.len()
            )));
        }
        let mut r = Reader::new(bytes);
        for ((_, t), slot) in self.variables.iter().zip(out.iter_mut()) {
            *slot = Value::read(*t, &mut r)?;
        }
        r.end("data package")
    }

    /// [`decode_into`](Self::decode_into) into a new vector.
    pub fn decode(&self, recipe: u8, bytes: &[u8]) -> Result<Vec<Value>, RtdeError> {
        let mut out: Vec<Value> = self.variables.iter().map(|(_, t)| t.zero()).collect();
        self.decode_into(recipe, bytes, &mut out)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: &[&str]) -> Vec<String> {
        n.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_recipe_from_its_setup_reply_encodes_and_decodes_packages() {
        let r = Recipe::from_setup(
            3,
            &names(&["timestamp", "actual_TCP_pose", "robot_mode"]),
            &names(&["DOUBLE", "VECTOR6D", "INT32"]),
        )
        .unwrap();
        assert_eq!(r.size(), 8 + 48 + 4);
        assert_eq!(r.index("robot_mode"), Some(2));
        let values = [
            Value::Double(12.5),
            Value::Vector6d([0.45, 0.0, 0.25, 3.0, 0.0, 0.0]),
            Value::Int32(7),
        ];
        let mut bytes = Vec::new();
        r.encode_into(&values, &mut bytes).unwrap();
        assert_eq!(bytes.len(), r.size());
        assert_eq!(r.decode(3, &bytes).unwrap(), values);
        assert_eq!(
            r.decode(4, &bytes),
            Err(RtdeError::WrongRecipe {
                got: 4,
                expected: 3
            })
        );
        assert!(matches!(
            r.decode(3, &bytes[..20]),
            Err(RtdeError::Truncated { .. })
        ));
        assert!(matches!(
            r.encode_into(&[Value::Int32(1), values[1], values[2]], &mut Vec::new()),
            Err(RtdeError::WrongValue { .. })
        ));
    }

    #[test]
    fn not_found_and_in_use_name_the_variable() {
        assert_eq!(
            Recipe::from_setup(
                0,
                &names(&["actual_q", "nope"]),
                &names(&["VECTOR6D", "NOT_FOUND"])
            ),
            Err(RtdeError::NotFound("nope".into()))
        );
        assert_eq!(
            Recipe::from_setup(0, &names(&["input_int_register_0"]), &names(&["IN_USE"])),
            Err(RtdeError::InUse("input_int_register_0".into()))
        );
        assert!(Recipe::from_setup(0, &names(&["a", "b"]), &names(&["DOUBLE"])).is_err());
    }
}
