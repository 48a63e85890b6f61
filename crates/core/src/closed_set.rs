//! [`closed_set!`]: an enum of named values (a closed set parsed from files, flags and result rows)
//! with its list and its names written once.
//!
//! Each variant is written with its name beside it (a literal, or a constant another set defines, so
//! that a name two sets share is written once); the macro gives the enum `ALL` (every value, in the
//! order written), `name()` (a `const fn`), `from_name()`, `Display`, and `Serialize` and
//! `Deserialize` as that name, so files, flags and result rows spell a value one way by
//! construction (serde's own derive would spell it a second time, from the variant's identifier). Written
//! `enum Name: "what it is"`, it also gives `FromStr`, whose error is the one shape every closed set
//! has, [`CoreError::Parse`](crate::error::CoreError::Parse): it names the set and lists every name
//! (`unknown what it is 'x' (expected one of: a, b, c)`), so no list of names is ever written twice.
//! What stays by hand is what differs between sets: extra derives (`Default`) and labels for
//! tables.

#[doc(hidden)]
pub use serde as __serde;

/// What every [`closed_set!`] enum is, for code that serves any of them (a command-line parser
/// whose possible values are the set's names, so that its help lists them all and never goes
/// stale).
pub trait ClosedSet: Sized + Copy + Send + Sync + 'static {
    /// Every name, in the order the set is written.
    const NAMES: &'static [&'static str];

    /// The value named `name`, if there is one.
    fn from_name(name: &str) -> Option<Self>;
}

/// A command-line parser for the closed set `T`: its possible values are the set's names, so a
/// flag's help lists every one and an unknown name is refused with the list.
#[cfg(feature = "cli")]
pub fn parser<T: ClosedSet + Clone>() -> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(T::NAMES)
        .map(|name| T::from_name(&name).expect("a possible value is one of the set's names"))
}

/// Define a closed set of named values. See the [module](crate::closed_set) documentation.
///
/// ```
/// ecnp_core::closed_set! {
///     /// A colour.
///     pub enum Colour {
///         /// Red.
///         Red => "red",
///         /// Green.
///         Green => "green",
///     }
/// }
/// assert_eq!(Colour::ALL, [Colour::Red, Colour::Green]);
/// assert_eq!(Colour::Green.name(), "green");
/// assert_eq!(Colour::from_name("red"), Some(Colour::Red));
/// assert_eq!(Colour::from_name("blue"), None);
/// assert_eq!(Colour::Red.to_string(), "red");
/// assert_eq!(<Colour as ecnp_core::closed_set::ClosedSet>::NAMES, ["red", "green"]);
/// // Files spell a value by its name, and an unknown name is refused with the list.
/// assert_eq!(serde_json::to_string(&Colour::Green).unwrap(), "\"green\"");
/// assert_eq!(serde_json::from_str::<Colour>("\"red\"").unwrap(), Colour::Red);
/// let err = serde_json::from_str::<Colour>("\"blue\"").unwrap_err().to_string();
/// assert!(err.starts_with("unknown variant `blue`, expected `red` or `green`"), "{err}");
///
/// ecnp_core::closed_set! {
///     /// A shape, parsed from a flag.
///     pub enum Shape: "shape" {
///         /// Round.
///         Circle => "circle",
///         /// Four sides.
///         Square => "square",
///     }
/// }
/// assert_eq!("square".parse::<Shape>().unwrap(), Shape::Square);
/// assert_eq!("cube".parse::<Shape>().unwrap_err().to_string(), "unknown shape 'cube' (expected one of: circle, square)");
/// ```
#[macro_export]
macro_rules! closed_set {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident : $what:literal {
            $( $(#[$vmeta:meta])* $variant:ident => $text:expr ),+ $(,)?
        }
    ) => {
        $crate::closed_set! {
            $(#[$meta])*
            $vis enum $name {
                $( $(#[$vmeta])* $variant => $text ),+
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = $crate::error::CoreError;

            fn from_str(s: &str) -> Result<$name, $crate::error::CoreError> {
                $name::from_name(s).ok_or_else(|| $crate::error::CoreError::Parse { what: $what, value: s.into(), expected: $name::names(", ") })
            }
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident => $text:expr ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        $vis enum $name {
            $( $(#[$vmeta])* $variant ),+
        }

        impl $name {
            /// Every value, in the order the set is written.
            pub const ALL: [$name; [$($text),+].len()] = [$($name::$variant),+];

            /// Its name in files, flags and result rows.
            pub const fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $text ),+
                }
            }

            /// The value named `name`, if there is one.
            pub fn from_name(name: &str) -> Option<$name> {
                $name::ALL.into_iter().find(|v| v.name() == name)
            }

            /// Every name, in order, joined by `sep` (for error messages).
            pub fn names(sep: &str) -> String {
                $name::ALL.map($name::name).join(sep)
            }
        }

        impl $crate::closed_set::ClosedSet for $name {
            const NAMES: &'static [&'static str] = &[$($text),+];

            fn from_name(name: &str) -> Option<$name> {
                $name::from_name(name)
            }
        }

        impl $crate::closed_set::__serde::Serialize for $name {
            fn serialize<S: $crate::closed_set::__serde::Serializer>(
                &self,
                serializer: S,
            ) -> ::std::result::Result<S::Ok, S::Error> {
                serializer.serialize_str(self.name())
            }
        }

        impl<'de> $crate::closed_set::__serde::Deserialize<'de> for $name {
            fn deserialize<D: $crate::closed_set::__serde::Deserializer<'de>>(
                deserializer: D,
            ) -> ::std::result::Result<$name, D::Error> {
                let name: ::std::string::String =
                    $crate::closed_set::__serde::Deserialize::deserialize(deserializer)?;
                $name::from_name(&name).ok_or_else(|| {
                    <D::Error as $crate::closed_set::__serde::de::Error>::unknown_variant(
                        &name,
                        <$name as $crate::closed_set::ClosedSet>::NAMES,
                    )
                })
            }
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}
