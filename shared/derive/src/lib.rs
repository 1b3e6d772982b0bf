//! `#[derive(WireLayout)]` for the message types of `softjig-shared`.
//!
//! The layout is read from the type's own definition: each field's name, its doc comment (which
//! names the unit) and its offset by `core::mem::offset_of!`, so the schema a bag carries cannot
//! drift from the struct. Structs with named fields and fieldless enums only: the rules of
//! `shared/src/msg` (`#[repr(C)]`, plain arrays, no pointers) are what makes a layout enough to
//! decode a sample.

use proc_macro::TokenStream;
use quote::quote;
use syn::{Data, DeriveInput, Fields, parse_macro_input};

/// The doc comment of an item or field, its lines joined by spaces.
fn doc(attrs: &[syn::Attribute]) -> String {
    attrs
        .iter()
        .filter(|a| a.path().is_ident("doc"))
        .filter_map(|a| match &a.meta {
            syn::Meta::NameValue(nv) => match &nv.value {
                syn::Expr::Lit(syn::ExprLit {
                    lit: syn::Lit::Str(s),
                    ..
                }) => Some(s.value().trim().to_string()),
                _ => None,
            },
            _ => None,
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn is_repr_c(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("repr")
            && a.parse_args_with(
                syn::punctuated::Punctuated::<syn::Ident, syn::Token![,]>::parse_terminated,
            )
            .is_ok_and(|list| list.iter().any(|i| i == "C"))
    })
}

/// Derives `softjig_shared::wire::WireLayout`.
#[proc_macro_derive(WireLayout)]
pub fn derive_wire_layout(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    let name = &input.ident;
    let name_str = name.to_string();
    let type_doc = doc(&input.attrs);
    if !is_repr_c(&input.attrs) {
        return syn::Error::new_spanned(name, "WireLayout needs #[repr(C)]")
            .to_compile_error()
            .into();
    }
    if !input.generics.params.is_empty() {
        return syn::Error::new_spanned(&input.generics, "WireLayout: no generic types")
            .to_compile_error()
            .into();
    }
    let body = match &input.data {
        Data::Struct(s) => {
            let Fields::Named(named) = &s.fields else {
                return syn::Error::new_spanned(name, "WireLayout: named fields only")
                    .to_compile_error()
                    .into();
            };
            let fields = named.named.iter().map(|f| {
                let ident = f.ident.as_ref().expect("named");
                let field = ident.to_string();
                let ty = &f.ty;
                let fdoc = doc(&f.attrs);
                quote! {
                    crate::wire::WireField {
                        name: #field.into(),
                        offset: ::core::mem::offset_of!(#name, #ident),
                        doc: #fdoc.into(),
                        ty: <#ty as crate::wire::WireLayout>::wire_type(),
                    }
                }
            });
            quote! {
                crate::wire::WireType::Struct {
                    name: #name_str.into(),
                    doc: #type_doc.into(),
                    size: ::core::mem::size_of::<#name>(),
                    fields: ::std::vec![#(#fields),*],
                }
            }
        }
        Data::Enum(e) => {
            let mut variants = Vec::new();
            for v in &e.variants {
                if !matches!(v.fields, Fields::Unit) {
                    return syn::Error::new_spanned(v, "WireLayout: fieldless enums only")
                        .to_compile_error()
                        .into();
                }
                let ident = &v.ident;
                let vname = ident.to_string();
                variants.push(quote! { (#vname.into(), #name::#ident as i64) });
            }
            quote! {
                crate::wire::WireType::Enum {
                    name: #name_str.into(),
                    doc: #type_doc.into(),
                    size: ::core::mem::size_of::<#name>(),
                    variants: ::std::vec![#(#variants),*],
                }
            }
        }
        Data::Union(_) => {
            return syn::Error::new_spanned(name, "WireLayout: no unions")
                .to_compile_error()
                .into();
        }
    };
    quote! {
        impl crate::wire::WireLayout for #name {
            fn wire_type() -> crate::wire::WireType {
                #body
            }
        }
    }
    .into()
}
